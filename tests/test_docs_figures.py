"""Figures the README states, re-measured: a figure that drifts from its command fails here.

Only figures a command gives in well under a minute are re-run (the paper's method needs no training);
the learned detectors' cross-validated figures are guarded by their own regression tests."""

import json
import re

from conftest import REPO
from soarguide.cli import main


def test_the_papers_method_as_published_gives_the_readmes_figure(shared_sky, capsys):
    assert main(["eval", str(shared_sky), "--config", str(REPO / "config" / "paper.toml"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    ba = doc["overall"]["ba"]
    worst = min(v["ba"] for v in doc["subsets"].values() if v.get("ba") is not None)
    readme = (REPO / "README.md").read_text()
    row = next(line for line in readme.splitlines() if line.startswith("| paper's method as published"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[-2] == f"{ba:.3f}" and cells[-1] == f"{worst:.2f}", (cells, ba, worst)
    assert re.search(rf"against {ba:.3f} for the paper's method", readme)
    assert doc["tiles"] == 4116
