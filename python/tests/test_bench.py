"""`python -m mirl.bench` runs and reports every row (a tiny budget: speed is not judged here)."""

from __future__ import annotations

import json
import subprocess
import sys

from mirl import bench


def test_the_benchmark_measures_every_row_and_prints_its_table(tmp_path):
    report = bench.run("grid", [1, 4], seconds=0.02, repeats=2)
    for key in ("single", "rust_single"):
        assert report[key]["median"] > 0 and len(report[key]["repeats"]) == 2
    for n in (1, 4):
        assert report["native"][n]["median"] > 0 and report["sync"][n]["median"] > 0
    text = bench.table(report)
    assert "| 4 |" in text and "Python's cost per step" in text
    out = tmp_path / "bench.json"
    done = subprocess.run(
        [sys.executable, "-m", "mirl.bench", "--seconds", "0.01", "--repeats", "1", "--copies", "2",
         "--observation", "egocentric", "--json", str(out)],
        capture_output=True, text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "egocentric view" in done.stdout and json.loads(out.read_text())["native"]["2"]["median"] > 0
    bad = subprocess.run([sys.executable, "-m", "mirl.bench", "--seconds", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--seconds must be positive" in bad.stderr
