"""Shared bits of the benchmark scripts: provenance and the result file."""

from __future__ import annotations

import datetime
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def git_commit() -> str:
    """HEAD's sha; the GPU runner gets the tree without .git, so GIT_COMMIT wins."""
    if os.environ.get("GIT_COMMIT"):
        return os.environ["GIT_COMMIT"]
    done = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return done.stdout.strip() or "unknown"


def write_result(out_dir: str, name: str, device, payload: dict) -> str:
    """Write payload + command, commit, device and date as <out_dir>/<name>.json."""
    date = datetime.date.today().isoformat()
    record = {
        "command": "python " + " ".join(sys.argv),
        "commit": git_commit(),
        "device": device.device_kind,
        "platform": device.platform,
        "date": date,
        **payload,
    }
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{name}-{device.platform}-{date}.json")
    with open(path, "w") as f:
        json.dump(record, f, indent=1)
    return path
