"""Inputs mean what they say (issue 7, section 3): one test per class, through the real CLI."""

import json
import math

import control
import numpy as np
import pytest

from auvmj.cli import build_parser, main
from auvmj.errors import InputError
from auvmj.linear.closed_loop import loop_stability
from auvmj.linear.metrics import MIN_STEP_RAD, NEGLIGIBLE_FINAL, lti_metrics, signal_metrics
from auvmj.plant import PAPER_PLANT
from auvmj.sim.environment import control_timing
from controllers import make


def _fails(argv, capsys, code=2):
    """Run the CLI; assert the exit status and one error line; return that line."""
    assert main(argv) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1, err
    return errors[0]


# --- help ---------------------------------------------------------------------------------------


def test_every_help_renders(capsys):
    from auvmj.cli import _command_modules

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    top = "".join(capsys.readouterr().out.split())  # compared without the wrapping
    assert "'option_strings'" not in top  # the garbled line of an unescaped %
    for module in _command_modules():
        assert "".join(module.HELP.split()) in top, module.NAME
        with pytest.raises(SystemExit) as exit_:
            main([module.NAME, "--help"])
        assert exit_.value.code == 0
        out = capsys.readouterr().out
        assert out.startswith(f"usage: auvmj {module.NAME}") and "%(" not in out


def test_the_commands_help_is_written_one_way():
    # One style in `auvmj --help`'s list, and the options several commands share described alike:
    # --mode as the servo model, an output file by what it holds (PNG, XML), not by argparse's OUT.
    from auvmj.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    for name, parser in commands.items():
        assert parser.description[0].islower() and not parser.description.endswith("."), name
        for action in parser._actions:
            if "--mode" in action.option_strings:
                assert action.help.startswith("servo model"), (name, action.help)
            if action.option_strings and action.metavar is None and action.nargs != 0 and not action.choices:
                raise AssertionError(f"auvmj {name} {action.option_strings[0]}: no metavar, shown as {action.dest.upper()}")


# --- negative numbers ---------------------------------------------------------------------------


def test_negative_numbers_need_no_equals_sign(capsys):
    parser = build_parser()
    args = parser.parse_args(["calibrate", "--num", "-1e-12", "--den", "1", "-1e1", "-.5E+1"])
    assert args.num == "-1e-12" and args.den == ["1", "-1e1", "-.5E+1"]
    assert parser.parse_args(["table", "--num", "-inf"]).num == "-inf"
    assert parser.parse_args(["run", "--controller", "pd", "--amplitude-deg", "-2.5e-1"]).amplitude_deg == -0.25
    # the values reach the commands' own checks, which name them
    assert "--num must be finite, got '-inf'" in _fails(["table", "--num", "-inf"], capsys)
    assert main(["table", "--num", "-1.7E0", "--den", "1", "1.06e1", "14.8", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["plant"] == {"b": -1.7, "a1": 10.6, "a0": 14.8}
    # an option that is not a number still is one
    with pytest.raises(SystemExit):
        parser.parse_args(["table", "--num", "-x"])


# --- control rate and duration ------------------------------------------------------------------


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--duration", "3", "--control-rate", "0.001"], "--control-rate 0.001 Hz: its period 1000 s is longer than --duration 3 s"),
        (["--duration", "3", "--control-rate", "1e-9"], "is longer than --duration 3 s"),  # sensor history of 1e12
        (["--duration", "3", "--control-rate", "0.4"], "--duration 3 s is not a whole number of control periods of 2.5 s"),
        (["--duration", "1", "--control-rate", "300"], "--control-rate 300 Hz: its period 0.00333333 s is not a whole number of physics steps"),
        (["--duration", "5001"], "--duration 5001 s is more than the 5,000,000 physics steps of 0.001 s (5000 s)"),
        (["--duration", "1e308"], "--duration 1e+308 s is more than the 5,000,000 physics steps"),
        (["--duration", "nan"], "--duration must be a positive number of seconds"),
        (["--duration", "2", "--step-time", "2"], "--duration (2 s) must be longer than --step-time (2 s)"),
        (["--amplitude-deg", "90"], "--amplitude-deg 90: a pitch step must be smaller than 90 deg"),
        (["--log", ""], "--log is empty"),
        (["--log", ".mcap"], "--log '.mcap' has no name before .mcap"),
    ],
)
def test_run_refuses_in_the_users_flags_and_units(extra, fragment, capsys):
    assert fragment in _fails(["run", "--controller", "pd_i", *extra], capsys)


def test_the_duration_is_what_was_asked(capsys):
    assert main(["run", "--controller", "pd", "--duration", "0.3", "--control-rate", "100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["metrics"]["window_s"] == pytest.approx(0.3, abs=1e-9)
    # 1.1 s / 1 ms is 1100.0000000000002 in floating point: still 1100 steps, not 1101
    timing = control_timing(1.1, 1000.0, 0.001, max_physics_steps=5_000_000)
    assert (timing.substeps, timing.control_steps) == (1, 1100)
    assert control_timing(5000.0, 1000.0, 0.001, max_physics_steps=5_000_000).physics_steps == 5_000_000
    with pytest.raises(InputError, match="duration_s 5000.01 s is more than"):  # library: parameter names
        control_timing(5000.01, 100.0, 0.001, max_physics_steps=5_000_000)


def test_output_names_at_the_edges(capsys):
    assert "--out '.png' has no name before .png" in _fails(["plot", "--out", ".png"], capsys)
    assert "--out is empty" in _fails(["plot", "--out", ""], capsys)
    assert "--window must be more than 0 and less than 10000 s, got 10000" in _fails(["plot", "--window", "1e4"], capsys)
    assert "--plot 'd/.png' has no name" in _fails(["fidelity", "--plot", "d/.png"], capsys)


# --- one stability check ------------------------------------------------------------------------


def _python_control_poles(controller):
    """Closed-loop poles by python-control: the plant with C_theta in the feedback path."""
    _, c_theta = controller.transfer_functions()
    g = PAPER_PLANT.transfer_function()
    return control.poles(control.feedback(g, c_theta))


@pytest.mark.parametrize("setting", ["pd_i.K_d=1000", "i_pd.K_i=10", "i_1st.p=-1", "i_pd.K_d=1e6"])
def test_unstable_gains_are_refused_by_every_command(setting, capsys):
    cid, rest = setting.split(".", 1)
    name, value = rest.split("=")
    controller = make(cid, **{name: float(value)})
    stability = loop_stability(PAPER_PLANT, controller)  # the non-raising form, for studies
    assert not stability.stable
    reference = _python_control_poles(controller)
    assert np.any(reference.real >= 0.0)  # python-control agrees the loop is unstable
    np.testing.assert_allclose(np.sort(stability.poles.real), np.sort(reference.real), rtol=1e-6, atol=1e-6)
    run = _fails(["run", "--controller", cid, "--set", setting, "--duration", "0.5"], capsys)
    assert stability.message in run and "--allow-unstable" in run
    table = _fails(["table", "--set", setting], capsys)
    assert stability.message in table
    assert stability.message in _fails(["sweep", "--controller", cid, "--set", setting], capsys)
    assert stability.message in _fails(["plot", "--set", setting, "--out", "never-written.png"], capsys)


def test_allow_unstable_runs_it_anyway(capsys):
    # the stern plane's stop bounds these loops (the hull's own restoring moment holds it against the stop),
    # so the run ends normally; a run that does diverge stops with the divergence error (test_loop.py)
    argv = ["run", "--controller", "i_pd", "--set", "i_pd.K_d=1e6", "--duration", "1", "--allow-unstable", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.err.count("running it anyway") == 1
    assert json.loads(captured.out)["saturated"] is True


# --- a response that never moves ----------------------------------------------------------------


def test_a_response_that_never_moves_is_not_settled(capsys):
    t = np.linspace(0.0, 5.0, 501)
    flat = signal_metrics(t, np.full_like(t, -2e-19), amplitude=0.0175)
    assert not flat.settled and flat.settling_time_s is None and flat.overshoot_pct is None
    assert "does not follow the step" in flat.reason and flat.steady_state_error == pytest.approx(1.0)
    # the linear path, same definition: a loop whose output cannot move (numerator 0)
    zero = lti_metrics([0.0], [1.0, 3.0, 2.0], amplitude=1.0)
    assert not zero.settled and zero.overshoot_pct is None and "does not follow" in zero.reason
    # the physical path: PD-I with K_i = 0 commands nothing (its loop keeps a pole at 0: refused without the flag)
    assert "[0] not in the left half-plane" in _fails(["run", "--controller", "pd_i", "--set", "pd_i.K_i=0"], capsys)
    assert main(["run", "--controller", "pd_i", "--set", "pd_i.K_i=0", "--duration", "3", "--allow-unstable",
                 "--json"]) == 0
    m = json.loads(capsys.readouterr().out)["metrics"]
    assert m["settled"] is False and m["settling_time_s"] is None and m["overshoot_pct"] is None
    assert abs(m["final_value"]) < NEGLIGIBLE_FINAL * math.radians(1.0) and "does not follow" in m["reason"]
    # a loop that settles away from its reference is still a response (the paper's PD, -3 % of the step)
    pd = lti_metrics(*_theta_loop("pd"), amplitude=1.0)
    assert pd.settled and pd.final_value == pytest.approx(-0.0308, abs=1e-3)


def _theta_loop(cid):
    from auvmj.linear.closed_loop import close_loop

    loop = close_loop(PAPER_PLANT, make(cid))
    return loop.theta_num, loop.den


def test_steps_below_the_floor_are_refused(capsys):
    floor_deg = math.degrees(MIN_STEP_RAD)
    err = _fails(["run", "--controller", "pd_i", "--amplitude-deg", "1e-300"], capsys)
    assert f"at least {floor_deg:.3g} deg ({MIN_STEP_RAD:g} rad)" in err and "trim residual" in err
    assert "--amplitude-deg 1e-300" in _fails(["fidelity", "--amplitude-deg", "1e-300", "--no-logs"], capsys)
    with pytest.raises(InputError, match="1e-09 rad"):
        lti_metrics(*_theta_loop("pd_i"), amplitude=1e-12)
    # at the floor the trim residual is still invisible: the metrics are those of a 1e-3 deg step (small
    # enough that sin(theta) is linear to 1e-10, unlike a 1 deg step)
    metrics = []
    for deg in (1.0001 * floor_deg, 1e-3):
        assert main(["run", "--controller", "i_2nd", "--amplitude-deg", repr(deg), "--duration", "3", "--json"]) == 0
        metrics.append(json.loads(capsys.readouterr().out)["metrics"])
    at_floor, small = metrics
    assert at_floor["settled"] and small["settled"]
    for key in ("overshoot_pct", "settling_time_s", "steady_state_error"):
        assert at_floor[key] == pytest.approx(small[key], rel=1e-6, abs=1e-9), key


# --- tune ---------------------------------------------------------------------------------------


def test_tune_reports_an_infeasible_controller_and_tunes_the_others(capsys):
    argv = ["tune", "--controller", "pd_i", "--controller", "i_1st", "--max-deflection", "12", "--maxiter", "1"]
    assert main([*argv, "--json"]) == 1
    rows = {r["id"]: r for r in json.loads(capsys.readouterr().out)["controllers"]}
    assert rows["pd_i"]["feasible"] is False and rows["pd_i"]["params"] is None
    assert "peak stern-plane command within 12 rad" in rows["pd_i"]["reason"]
    assert "same for every candidate" in rows["pd_i"]["reason"]  # its peak does not depend on K_i
    assert rows["i_1st"]["feasible"] is True and rows["i_1st"]["peak_deflection"] <= 12 * (1 + 1e-9)
    assert main(argv) == 1
    out = capsys.readouterr().out
    assert "pd_i), 5 evaluations: NOT FEASIBLE" in out and "I-first-order compensator (i_1st)" in out


def test_tune_says_an_extreme_amplitude_is_the_cause(capsys):
    argv = ["tune", "--controller", "i_pd", "--max-deflection", "0.4", "--amplitude", "1e300", "--json",
            "--maxiter", "1"]
    assert main(argv) == 1
    captured = capsys.readouterr()
    (row,) = json.loads(captured.out)["controllers"]
    assert "within 0.4 rad for a 1e+300 rad step" in row["reason"] and "unstable" not in row["reason"]
    assert "overflow" not in captured.err


# --- fidelity and sweep -------------------------------------------------------------------------


def test_fidelity_runs_a_repeated_id_once_and_checks_everything_first(tmp_path, capsys):
    argv = ["fidelity", "--mode", "ideal", "--controller", "pd_i", "--controller", "pd_i", "--duration", "1",
            "--log-dir", str(tmp_path)]
    assert main(argv) == 1  # a 1 s window: nothing settles, out of tolerance
    captured = capsys.readouterr()
    rows = [line for line in captured.out.splitlines() if line.startswith("ideal ")]
    assert len(rows) == 1 and "unsettled" in rows[0]
    assert "1 MCAP files" in captured.out and sorted(p.name for p in tmp_path.iterdir()) == ["pd_i_ideal.mcap"]
    header = next(line for line in captured.out.splitlines() if line.startswith("mode "))
    # every cell ends where its column title ends, with a space after it: no two cells run together
    from auvmj.studies.fidelity import _COLUMNS

    for title, _ in _COLUMNS:
        end = header.index(title) + len(title)
        assert rows[0][end - 1] != " " and rows[0][end] == " ", title
    # bad input is refused before anything runs or is made, on either engine
    for engine in ("batch", "loop"):
        for bad, fragment in ((["--duration", "nan"], "--duration must be a positive number"),
                              (["--duration", "2.0005"], "--duration 2.0005 s is not a whole number")):
            logs = tmp_path / f"new-{engine}"
            err = _fails(["fidelity", "--engine", engine, "--log-dir", str(logs), *bad], capsys)
            assert fragment in err and not logs.exists()


def test_sweep_checks_every_amplitude_before_the_first_run(capsys):
    for engine in ("batch", "loop"):
        argv = ["sweep", "--engine", engine, "--controller", "pd_i", "--duration", "1", "--amplitudes-deg", "1"]
        assert "--amplitudes-deg must be finite" in _fails([*argv, "nan"], capsys)
        assert "--amplitudes-deg 95: a pitch step must be smaller than 90 deg" in _fails([*argv, "95"], capsys)
        assert "--duration 1.0005 s is not" in _fails([*argv, "2", "--duration", "1.0005"], capsys)


# --- long runs: compact recording, progress -----------------------------------------------------


def test_run_reports_progress_and_keeps_only_the_signals():
    from auvmj.sim.episode import EpisodeRunner
    from auvmj.sim.setup import step_config
    from auvmj.vehicle.calibration import build_model

    runner = EpisodeRunner(step_config(make("i_1st"), math.radians(1.0), duration_s=10.0, mode="realistic"),
                           model=build_model(mode="realistic"))
    seen = []
    episode = runner.run(progress=seen.append)
    assert seen[-1] == 1.0 and seen == sorted(seen) and len(seen) >= 5  # every 2000 physics steps, and the end
    # what the episode keeps: 5 float64 signals per physics step, nothing else of the recording
    steps = runner.timing.physics_steps
    assert sum(a.nbytes for a in episode.signals.values()) == 5 * 8 * (steps + 1)
    assert all(a.flags.c_contiguous and a.dtype == np.float64 for a in episode.signals.values())


def test_progress_shows_on_a_terminal_only(monkeypatch, capsys):
    import os
    import sys

    import auvmj.commands._common as common

    # not a terminal (pytest's capture): a run prints only its report
    assert main(["run", "--controller", "pd", "--duration", "1"]) == 0
    assert capsys.readouterr().err == ""
    # a real terminal (a pseudo-terminal), with the few-seconds delay set to zero
    leader, follower = os.openpty()
    with os.fdopen(follower, "w") as tty:
        monkeypatch.setattr(sys, "stderr", tty)
        monkeypatch.setattr(common, "PROGRESS_AFTER_S", 0.0)
        assert main(["run", "--controller", "pd", "--duration", "1", "--json"]) == 0  # --json: silent
        tty.flush()
        os.set_blocking(leader, False)
        with pytest.raises(BlockingIOError):
            os.read(leader, 1000)
        assert main(["run", "--controller", "pd", "--duration", "1"]) == 0
        tty.flush()
        shown = os.read(leader, 10000).decode()
    os.close(leader)
    assert "auvmj run: 100 %" in shown


def test_step_and_tracking_windows_are_both_reported(capsys):
    # 10 s run, step at 0, transient 2 s: the step metrics see 10 s, the tracking figures 8 s
    assert main(["run", "--controller", "pd", "--duration", "10", "--control-rate", "100", "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)["metrics"]
    assert metrics["window_s"] == pytest.approx(10.0, abs=1e-9)
    assert metrics["tracking_window_s"] == pytest.approx(8.0, abs=1e-9)


# --- auvmj.inputs: files too deep or that loop ---------------------------------------------------------


def test_toml_nested_5000_deep_is_one_input_error_not_a_recursion_error():
    from auvmj.inputs import parse_toml

    with pytest.raises(InputError, match="campaign file nests arrays or tables too deeply"):
        parse_toml("x = " + "[" * 5000 + "]" * 5000, "campaign file")
    with pytest.raises(InputError, match="campaign file is not valid TOML"):
        parse_toml("x = ", "campaign file")
    assert parse_toml("x = [[1]]", "campaign file") == {"x": [[1]]}


def test_a_symbolic_link_loop_is_one_input_error_not_a_runtime_error(tmp_path):
    from auvmj.inputs import open_regular, resolve_path

    (tmp_path / "a.csv").symlink_to(tmp_path / "b.csv")
    (tmp_path / "b.csv").symlink_to(tmp_path / "a.csv")
    with pytest.raises(InputError, match=r"reference file '.*a.csv' cannot be resolved: a symbolic-link loop"):
        resolve_path(tmp_path / "a.csv", "reference file")
    with pytest.raises(InputError, match="Too many levels of symbolic links"):
        with open_regular(tmp_path / "a.csv", "reference file", "a CSV file"):
            pass
