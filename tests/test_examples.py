"""Every Python example in examples/ runs (shortened by MAGLEV_EXAMPLE_QUICK) and says
what it is meant to show."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(script: str, out: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, MAGLEV_EXAMPLE_QUICK="1",
               PYTHONPATH=os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, str(EXAMPLES / script), str(out)], env=env,
                          cwd=out.parent, capture_output=True, text=True, timeout=900)


def test_every_python_example_is_tested_here():
    assert {p.name for p in EXAMPLES.glob("*.py")} == set(CASES)


CASES = {
    "user_pid.py": (["user_pid.png"], ["compiled vs plain Python"]),
    "simulate_case1.py": (["case1_controllers.png"], ["arc-yt", "Case 1"]),
    "monte_carlo.py": ([], ["arc    :", "arc-yt :"]),
    "delay_margin.py": (["bode_pd_arc.png"], ["exact delay margin", "python-control"]),
}


@pytest.mark.parametrize("script", sorted(CASES))
def test_the_example_runs_and_writes_what_it_says(script, tmp_path):
    out = tmp_path / "out"
    r = _run(script, out)
    assert r.returncode == 0, r.stderr[-3000:]
    files, words = CASES[script]
    for f in files:
        assert (out / f).stat().st_size > 10_000, f
    for w in words:
        assert w in r.stdout, (w, r.stdout)
    if script == "user_pid.py":  # the compiled law equals its plain-Python run
        diff = float(r.stdout.split("max gap difference ")[1].split()[0])
        assert diff < 1e-9
    if script == "monte_carlo.py":  # what the example is meant to show
        arc = r.stdout.split("arc    :")[1].split(" of ")[0]
        yt = r.stdout.split("arc-yt :")[1].split(" of ")[0]
        assert int(arc) >= 8 and int(yt) == 0
