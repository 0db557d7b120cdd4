"""The command's entry point sets OMP_WAIT_POLICY=PASSIVE before anything loads OpenMP."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"


def _python(code: str, **env: str) -> str:
    e = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    e["PYTHONPATH"] = os.pathsep.join([str(SRC), e.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    e.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.strip()


def test_cli_main_sets_passive_wait_policy_before_torch():
    code = ("import os, sys; import quacamfm.cli.main; "
            "print(os.environ.get('OMP_WAIT_POLICY'), 'torch' in sys.modules)")
    assert _python(code) == "PASSIVE False"
    assert _python(code, OMP_WAIT_POLICY="ACTIVE") == "ACTIVE False"  # the user's value wins


def test_python_dash_m_quacamfm_runs():
    code = ("import runpy, sys; sys.argv = ['quacamfm', '--version']; "
            "runpy.run_module('quacamfm', run_name='__main__')")
    e = {k: v for k, v in os.environ.items()}
    e["PYTHONPATH"] = str(SRC)
    out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.strip()
