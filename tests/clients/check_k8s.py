"""The Kubernetes manifests of deploy/k8s/ (docs/overnight.md, "Shards on a cluster"),
checked without a cluster: valid YAML, batch/v1 Jobs with what the API
requires, an Indexed shard Job whose --shard count is its completions and
whose shard folders are the ones the merge Job reads, a study that
`grindmc check` accepts, a ReadWriteMany claim of the name both Jobs
mount; and the repository's Dockerfile, read as a linter would without a
builder: a multi-stage build whose last stage runs the grindmc binary the
build stage installed with the overnight profile, from a working folder
where the Jobs' study path exists.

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
    check_claim(Path(folder) / "grindmc-pvc.yaml", [shards, merge])
    check_dockerfile(Path(folder).parent.parent / "Dockerfile", [shards, merge], run[2])
    print(f"deploy/k8s: shard Job of {count} shards, its merge Job, their volume claim and the Dockerfile are consistent")


def claims(doc: dict) -> set[str]:
    volumes = doc["spec"]["template"]["spec"].get("volumes", [])
    return {v["persistentVolumeClaim"]["claimName"] for v in volumes if "persistentVolumeClaim" in v}


def check_claim(path: Path, jobs: list[dict]) -> None:
    (doc,) = [d for d in yaml.safe_load_all(path.read_text()) if d is not None]
    assert doc.get("apiVersion") == "v1" and doc.get("kind") == "PersistentVolumeClaim", f"{path}: {doc.get('kind')}"
    name = doc["metadata"]["name"]
    for j in jobs:
        assert claims(j) == {name}, f"{j['metadata']['name']} mounts {claims(j)}, {path} claims {name}"
    modes = doc["spec"]["accessModes"]
    assert "ReadWriteMany" in modes, f"{path}: {modes}: the shard pods on many nodes write at once"
    size = doc["spec"]["resources"]["requests"]["storage"]
    assert re.fullmatch(r"[0-9]+(Gi|Ti)", size), f"{path}: storage {size!r}"


def check_dockerfile(path: Path, jobs: list[dict], study: str) -> None:
    lines = [l.strip() for l in path.read_text().splitlines() if l.strip() and not l.lstrip().startswith("#")]
    stages = [i for i, l in enumerate(lines) if l.startswith("FROM ")]
    assert len(stages) >= 2, f"{path}: {len(stages)} stage(s), want a build stage and a runtime stage"
    build_name = lines[stages[0]].split()[-1]
    assert lines[stages[0]].split()[-2].upper() == "AS", f"{path}: the build stage is not named"
    build = lines[stages[0] : stages[-1]]
    final = lines[stages[-1] :]
    assert any("cargo install" in l and "--locked" in l and "--profile overnight" in l for l in build), (
        f"{path}: the build stage does not `cargo install --locked … --profile overnight`"
    )
    copied = [l for l in final if l.startswith(f"COPY --from={build_name} ")]
    assert any(l.split()[-1] in ("/usr/local/bin/grindmc", "/usr/local/bin/") for l in copied), (
        f"{path}: the runtime stage does not put grindmc on the PATH"
    )
    workdir = [l.split(maxsplit=1)[1] for l in final if l.startswith("WORKDIR ")]
    assert workdir, f"{path}: no WORKDIR in the runtime stage"
    study_copied = [l.split() for l in final if l.startswith("COPY ") and not l.startswith("COPY --from")]
    top = study.split("/")[0]
    assert any(w[-2] == top and w[-1].rstrip("/") == f"{workdir[-1].rstrip('/')}/{top}" for w in study_copied), (
        f"{path}: the Jobs run {study} from {workdir[-1]}, where no COPY puts {top}/"
    )
    images = {c["image"] for j in jobs for c in j["spec"]["template"]["spec"]["containers"]}
    assert len(images) == 1, f"the Jobs run different images: {images}; shards and merge need the same grindmc"


if __name__ == "__main__":
    main(*sys.argv[1:3])
