"""The amplitude sweep: linear predictions hold while the plane is inside its limits, and then do not."""

import json
import math

import pytest

from auvmj.cli import main
from auvmj.sim.episode import run_episode
from auvmj.sim.setup import step_config
from auvmj.studies.sweep import amplitude_sweep
from auvmj.vehicle.calibration import build_model, max_holdable_pitch_rad
from controllers import make


def test_sweep_rows_are_the_episodes_and_mark_the_limits():
    c = make("pd_i")
    largest = max_holdable_pitch_rad(build_model(mode="ideal"))
    small, big = math.radians(0.5), math.radians(4.0)
    rows = amplitude_sweep(c, [small, big], mode="ideal", duration_s=6.0)
    direct = run_episode(step_config(c, small, duration_s=6.0, mode="ideal"))
    assert rows[0].physical.to_dict() == direct.metrics.to_dict()
    assert rows[0].holdable and not rows[0].saturated
    assert abs(rows[0].delta["settling_time_s"]) < 0.02 * rows[0].linear.settling_time_s
    assert not rows[1].holdable and rows[1].saturated and big > largest
    # held at the stop, the hull settles short of the reference: to the pitch the full plane can hold
    assert rows[1].physical.final_value == pytest.approx(largest, rel=2e-3)


def test_sweep_cli(capsys):
    assert main(["sweep", "--controller", "i_2nd", "--amplitudes-deg", "1", "--mode", "ideal",
                 "--duration", "6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "i_2nd" and len(out["rows"]) == 1
    assert main(["sweep", "--controller", "i_2nd", "--amplitudes-deg", "0"]) == 2
    assert "non-zero" in capsys.readouterr().err


@pytest.mark.parametrize(("sets", "missing"), [
    (["--set", "pd.K_pc=0"], 3),  # a loop that does not follow the step: no overshoot, no settling time
    ([], 0),
])
def test_sweep_table_has_every_cell(sets, missing, capsys):
    # The linear loop of a PD with K_pc = 0 has no overshoot or settling time: the report says n/a
    # (it was an internal error: None formatted as a number; empty cells for the differences).
    assert main(["sweep", "--controller", "pd", *sets, "--amplitudes-deg", "1", "--duration", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.lstrip().startswith("step deg"))
    row = lines[header + 1].split()
    assert len(row) == 9, row  # every column filled
    assert row.count("n/a") == missing, row
    assert ("overshoot n/a" in lines[1]) == bool(sets)


def test_sweep_plot_is_written_and_its_path_checked_first(tmp_path, capsys):
    png = tmp_path / "sweep.png"
    assert main(["sweep", "--controller", "i_1st", "--amplitudes-deg", "1", "2.6", "--duration", "4",
                 "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert f"wrote {png}" in capsys.readouterr().err
    assert main(["sweep", "--controller", "i_1st", "--plot", str(tmp_path / "sweep.txt")]) == 2
    assert "--plot" in capsys.readouterr().err and not (tmp_path / "sweep.txt").exists()


def test_a_saturated_holdable_step_reaches_its_reference_with_anti_windup():
    """On the realistic vehicle, the I-second-order compensator's 2.5 deg step (holdable: the largest
    is 2.87 deg) saturates in its transient; with the integrator alone held it still settles on the
    reference, as the unsaturated steps do (holding the whole state had left it on the stop)."""
    a = math.radians(2.5)
    row, = amplitude_sweep(make("i_2nd"), [a], mode="realistic", duration_s=15.0)
    assert row.saturated and row.holdable
    assert abs(row.physical.steady_state_error) < 1e-3 and row.physical.settled
    assert row.physical.final_value == pytest.approx(a, rel=1e-3)
