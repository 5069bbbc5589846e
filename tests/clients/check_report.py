"""Renders a grindmc report in headless Chromium and checks the screenshot
is not blank: the page's figures must have been drawn (the plot colours of
the figures, in the upper and in the lower half of the page, and the
force-limit line are on the page in quantity).

usage: python3 tests/clients/check_report.py RESULT_DIR/report.html SCREENSHOT.png
"""

import pathlib
import subprocess
import sys
import tempfile

from PIL import Image

CONTACT = (31, 102, 178)  # src/report/plots.rs CONTACT
LIMIT = (200, 30, 30)  # src/report/plots.rs LIMIT
LOWER = (230, 140, 0)  # src/report/plots.rs LOWER, the fn_min_limit line
HEIGHT = 10000  # the page: verdict, tables, 13 figures


def near(pixel, colour, tol=12):
    return all(abs(a - b) <= tol for a, b in zip(pixel, colour))


def main():
    report = pathlib.Path(sys.argv[1]).resolve()
    shot = pathlib.Path(sys.argv[2]).resolve()
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [
                "chromium",
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                "--hide-scrollbars",
                f"--window-size=1100,{HEIGHT}",
                f"--screenshot={shot}",
                report.as_uri(),
            ],
            check=True,
            timeout=120,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    image = Image.open(shot).convert("RGB")
    width, height = image.size
    raw = image.tobytes()
    pixels = [tuple(raw[i : i + 3]) for i in range(0, len(raw), 3)]
    non_white = sum(1 for p in pixels if p != (255, 255, 255))
    contact = sum(1 for p in pixels if near(p, CONTACT))
    # The lower half holds the histograms, drivers and the nominal trace.
    lower = pixels[len(pixels) // 2 :]
    contact_lower = sum(1 for p in lower if near(p, CONTACT))
    limit = sum(1 for p in pixels if near(p, LIMIT))
    lower_limit = sum(1 for p in pixels if near(p, LOWER))
    colours = len(set(pixels))
    print(
        f"screenshot {width}x{height}: {non_white / len(pixels):.1%} not white, "
        f"{colours} colours, {contact} px of the contact colour ({contact_lower} in the lower half), "
        f"{limit} px of the limit line, {lower_limit} px of the lower limit"
    )
    failures = []
    if (width, height) != (1100, HEIGHT):
        failures.append(f"unexpected size {width}x{height}")
    if non_white < 0.05 * len(pixels):
        failures.append("the page is (nearly) blank")
    if colours < 50:
        failures.append("too few colours for rendered plots")
    if contact < 500:
        failures.append("the contact-loss / force-envelope figures did not render")
    if contact_lower < 500:
        failures.append("the histograms / drivers / trace figures did not render")
    if limit < 100:
        failures.append("the force-limit line did not render")
    if lower_limit < 100:
        failures.append("the fn_min_limit lines (envelope, fn_min histograms) did not render")
    for f in failures:
        print("FAIL:", f)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
