"""The documentation site builds from the sources without a warning, and its tutorial is
made of the examples the suite runs (so it cannot drift from the code)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_site_builds_strictly_and_the_tutorial_is_the_tested_examples(tmp_path):
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                        str(site)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    tutorial = (site / "tutorial" / "index.html").read_text()
    for example in ("simulate_case1.py", "user_pid.py", "monte_carlo.py", "delay_margin.py"):
        first = next(line for line in (ROOT / "examples" / example).read_text().splitlines()
                     if line.startswith("def "))
        assert first.split("(")[0].replace("def ", "") in tutorial, example
    api = "".join(p.read_text() for p in (site / "api").rglob("index.html"))
    for name in ("loop_margins", "to_control", "TuneSpec", "simulate_batch", "step_info",
                 "register_controller", "export_c"):
        assert name in api, name
