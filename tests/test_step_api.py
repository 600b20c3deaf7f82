"""The step API: a run driven from outside is the same run, and safety layers plug in."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from safetrack.config import build, load_builtin, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.safety import (
    SafetyCommand,
    SetsSetpoint,
    layer_names,
    make_layer,
    register_layer,
)
from safetrack.simulator import Outcome, recorded_scan, simulate

SMALL = {
    "sensing": {"type": "lidar", "n_beams": 90, "gap_margin": True, "trusted_range": 5.0},
    "world": {"circles": [{"center": [4.0, 0.8], "radius": 0.6}]},
    "start": [0.0, 0.0, 0.0],
    "path": [[0.0, 0.0, 0.0], [7.0, 0.0, 0.0]],
    "simulation": {"t_max": 30.0},
}


def test_stepping_by_hand_is_simulate_bit_for_bit():
    loop, x0 = build(parse_scenario(SMALL))
    whole = simulate(loop, x0)
    run = loop.begin(x0)
    obs = run.reset()
    assert obs.step == 0 and obs.scan is not None and obs.scan.n_beams == 90
    steps = 0
    while not run.done:
        run.step()
        steps += 1
    by_hand = run.result()
    assert steps == whole.steps
    assert by_hand.outcome == whole.outcome
    for key in ("x", "g", "g_bar", "delta_e", "true_clearance"):
        np.testing.assert_array_equal(by_hand.trajectory[key], whole.trajectory[key])
    with pytest.raises(RuntimeError, match="call reset"):
        run.step()


def test_run_keeps_its_scans():
    loop, x0 = build(parse_scenario(SMALL))
    result = simulate(loop, x0)
    arrays = result.arrays
    assert arrays["scan_ranges"].shape[1] == 90
    np.testing.assert_array_equal(arrays["scan_step"][:3], [0, 10, 20])  # every 0.1 s
    scan = recorded_scan(arrays, 10)
    again = loop.sensor.sense(result.trajectory["y"][10, :2], 10)
    np.testing.assert_array_equal(scan.ranges, again.ranges)
    np.testing.assert_allclose(scan.hits, again.hits)


def test_a_target_replaces_the_reference():
    loop, x0 = build(parse_scenario(SMALL))
    run = loop.begin(x0)
    run.reset()
    out = run.step(np.array([0.0, 3.0]))  # the agent points up, away from the path
    # ḡ lies on the segment from g to the target, within the local safe zone.
    g_bar = out.command.g_bar
    assert g_bar[0] == pytest.approx(0.0) and 0 < g_bar[1] <= 3.0
    with pytest.raises(ScenarioError.__mro__[1], match="target: must have 2 or 3"):
        run.step(np.zeros(5))


@register_layer
@dataclass(frozen=True)
class HoldStill(SetsSetpoint):
    """A test layer: never moves the set point."""

    name: ClassVar[str] = "test-hold"

    def begin(self, context):
        return self

    def step(self, observation):
        return SafetyCommand(observation.g, status=1, record={"my_value": 7.0})

    def report(self):
        return {"held": True}


def test_a_registered_layer_runs_from_a_scenario():
    assert "test-hold" in layer_names()
    data = {**SMALL, "safety": {"method": "test-hold"}, "simulation": {"t_max": 1.0}}
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    assert result.outcome == Outcome.TIMEOUT
    np.testing.assert_array_equal(result.trajectory["g"][-1], [0.0, 0.0, 0.0])
    assert np.all(result.trajectory["layer_my_value"] == 7.0)
    assert np.all(np.isnan(result.trajectory["delta_e"]))
    assert result.extras["held"] is True
    with pytest.raises(ScenarioError, match="safety.speed: unknown key for safety layer"):
        make_layer("test-hold", {"speed": 1})


def test_run_method_option_swaps_the_layer():
    loop, _ = build(load_builtin("fig3"), method="cbf-qp")
    assert loop.safety.name == "cbf-qp"
    with pytest.raises(ScenarioError, match="--method: unknown safety layer"):
        build(load_builtin("fig3"), method="nope")


def test_audit_row_for_a_barn_world_that_fails_to_build(tmp_path):
    """A BARN world that cannot be read gives an invalid-start row naming the file (this used
    to raise UnboundLocalError)."""
    from safetrack.campaigns.audit import AuditSettings, audit_run

    broken = tmp_path / "world_9.world"
    broken.write_text("<sdf><model name='unit_cylinder_0'><pose>1 2")
    row = audit_run(0, AuditSettings(runs=1, kinds=("barn",), barn_worlds=(str(broken),)))
    assert row["outcome"] == "invalid-start"
    assert row["world"] == "world_9.world"
    assert "corrupt SDF/XML" in row["error"]


def test_an_interrupt_inside_a_compiled_kernel_is_an_interrupt():
    """Ctrl-C while numba code runs surfaces as a SystemError around the KeyboardInterrupt: the
    run ends interrupted (exit 130 from the CLI), with the record so far kept."""
    loop, x0 = build(parse_scenario(SMALL))
    run = loop.begin(x0)
    run.reset()
    advance = run._advance
    calls = []

    def interrupted_kernel(*args):
        calls.append(1)
        if len(calls) == 5:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise SystemError("returned a result with an exception set") from exc
        return advance(*args)

    run._advance = interrupted_kernel
    result = run.run()
    assert result.outcome == Outcome.INTERRUPTED
    assert result.steps == 4
    assert "interrupted by the user at step 4" in result.incomplete_reason
