"""The Kubernetes manifests of deploy/k8s/ (docs/overnight.md, "Shards on a cluster"),
checked without a cluster: valid YAML, batch/v1 Jobs with what the API
requires, an Indexed shard Job whose --shard count is its completions and
whose shard folders are the ones the merge Job reads, and a study that
`grindmc check` accepts.

    python3 check_k8s.py deploy/k8s GRINDMC
"""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import yaml


def job(path: Path) -> dict:
    docs = [d for d in yaml.safe_load_all(path.read_text()) if d is not None]
    assert len(docs) == 1, f"{path}: {len(docs)} documents, want one Job"
    doc = docs[0]
    assert doc.get("apiVersion") == "batch/v1", f"{path}: apiVersion {doc.get('apiVersion')}"
    assert doc.get("kind") == "Job", f"{path}: kind {doc.get('kind')}"
    name = doc["metadata"]["name"]
    assert re.fullmatch(r"[a-z0-9]([-a-z0-9]*[a-z0-9])?", name) and len(name) <= 63, f"{path}: name {name!r}"
    pod = doc["spec"]["template"]["spec"]
    assert pod["restartPolicy"] in ("OnFailure", "Never"), f"{path}: restartPolicy {pod['restartPolicy']}"
    volumes = {v["name"] for v in pod.get("volumes", [])}
    for c in pod["containers"]:
        assert c["name"] and c["image"], f"{path}: a container without name or image"
        for m in c.get("volumeMounts", []):
            assert m["name"] in volumes, f"{path}: volumeMount {m['name']} has no volume"
    return doc


def grindmc_words(doc: dict) -> list[str]:
    (container,) = doc["spec"]["template"]["spec"]["containers"]
    command = container["command"]
    assert command[:2] == ["sh", "-c"], f"command {command}"
    return shlex.split(command[2])


def main(folder: str, grindmc: str) -> None:
    shards = job(Path(folder) / "grindmc-shards.yaml")
    merge = job(Path(folder) / "grindmc-merge.yaml")
    spec = shards["spec"]
    assert spec["completionMode"] == "Indexed"
    run = grindmc_words(shards)
    assert run[:2] == ["grindmc", "run"], run
    shard = run[run.index("--shard") + 1]
    index, count = shard.split("/")
    assert index == "$JOB_COMPLETION_INDEX", shard
    assert int(count) == spec["completions"], f"--shard …/{count} but {spec['completions']} completions"
    out = run[run.index("--out") + 1]
    assert out.endswith("/$JOB_COMPLETION_INDEX"), out
    merged = grindmc_words(merge)
    assert merged[:2] == ["grindmc", "merge"] and len(merged) == 4, merged
    assert merged[3] == out.removesuffix("$JOB_COMPLETION_INDEX") + "*", f"merge reads {merged[3]}, shards write {out}"
    # The study the Job names exists and validates.
    subprocess.run([grindmc, "check", run[2]], check=True, stdout=subprocess.DEVNULL)
    print(f"deploy/k8s: shard Job of {count} shards and its merge Job are consistent")


if __name__ == "__main__":
    main(*sys.argv[1:3])
