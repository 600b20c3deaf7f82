from __future__ import annotations

import os
from pathlib import Path

import pytest

# The command line's runs in the tests compile in their own process, as a library user's do:
# a parallel-compile helper per run would only compete with the suite for its two cores
# (tests/test_precompile.py tests the helper itself).
os.environ.setdefault("SAFETRACK_COMPILE_AHEAD", "0")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
#: Tests that read ../shared (the BARN worlds) skip, saying why, where it is absent.
requires_shared = pytest.mark.skipif(
    not (SHARED / "data/barn").is_dir(), reason="../shared/data/barn is not beside this checkout"
)


@pytest.fixture(scope="session")
def paper_design():
    from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV, omni_lti_system
    from safetrack.regulator.design import design_output_regulator

    return design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)


@pytest.fixture(scope="session")
def fig3_run():
    from safetrack.config import build, load_builtin
    from safetrack.simulator import simulate

    loop, x0 = build(load_builtin("fig3"))
    return loop, simulate(loop, x0)
