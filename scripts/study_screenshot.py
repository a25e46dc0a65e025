"""Takes the README's screenshot of a rich query in the study app (docs/study.png).

Starts `richpref study serve` on the default (paper-scale) driving artifact and a throwaway
database, joins as participant 2 (who starts with the rich block) in headless Chromium,
answers the comparison and the feature, and captures the page mid-animation.

    .venv/bin/python scripts/study_screenshot.py [--artifacts artifacts] [--out docs/study.png]
"""

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from playwright.sync_api import sync_playwright

ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]


def main() -> None:
    """Serves the study, joins it in Chromium and writes the screenshot."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--artifacts", default="artifacts")
    parser.add_argument("--out", default="docs/study.png")
    args = parser.parse_args()
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with tempfile.TemporaryDirectory() as tmp:
        server = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "richpref.cli",
                "study",
                "serve",
                "--db",
                f"{tmp}/s.db",
                "--port",
                str(port),
                "--artifacts",
                args.artifacts,
            ],
            stdout=subprocess.DEVNULL,
        )
        url = f"http://127.0.0.1:{port}"
        try:
            for _ in range(600):
                try:
                    if httpx.get(f"{url}/api/meta", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.5)
            httpx.post(f"{url}/api/participants", json={"consent": True})  # participant 1
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
                page = browser.new_page(viewport={"width": 1000, "height": 1080})
                page.goto(url)
                page.check("#consent-box")
                page.click("#start")
                page.wait_for_selector("#feature-set:not([hidden])")
                page.check("input[name=choice][value=left]")
                page.check("input[name=feature][value=cars]")
                page.click("#replay")
                page.wait_for_timeout(2100)
                page.screenshot(path=args.out, full_page=True)
                browser.close()
        finally:
            server.terminate()
            server.wait(30)
    print(Path(args.out).resolve())


if __name__ == "__main__":
    main()
