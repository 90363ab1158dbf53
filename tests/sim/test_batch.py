"""The batched engine against its references: the per-sample controller and the dm_control loop.

References: :class:`controllers.discrete.DiscreteController` (the bank must equal it sample by
sample), :class:`auvmj.sim.episode.EpisodeRunner` (the dm_control loop; the batch must give its pitch
trajectory within 1e-9 rad and its metrics within 1e-6 relative, issue 8), and plain ``mj_step`` for
the open-loop seam.
"""

import dataclasses
import math
import re
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from auvmj.errors import InputError, PhysicsError
from auvmj.runlog.read import read_run_log
from auvmj.sim.batch import run_batch
from auvmj.sim.episode import SaturationWarning, run_episode, write_episode_log
from auvmj.sim.setup import step_config
from controllers import CONTROLLER_IDS, make
from controllers.bank import DiscreteControllerBank
from controllers.discrete import DiscreteController

ONE_DEG = math.radians(1.0)
THREE_DEG = math.radians(3.0)  # beyond the largest holdable pitch (2.87 deg): saturates, end stop active
TRAJECTORY_TOL = 1e-9  # rad (issue 8)
METRIC_REL_TOL = 1e-6


def test_bank_equals_the_per_sample_controller_for_all_five_saturated_or_not():
    rng = np.random.default_rng(1)
    dcs = []
    for cid in CONTROLLER_IDS:
        dcs += [DiscreteController(make(cid), 1e-3, limit=0.436),  # rarely saturated
                DiscreteController(make(cid), 1e-2, limit=0.02),  # mostly saturated, anti-windup
                DiscreteController(make(cid), 1e-2, limit=0.02, anti_windup=False),
                DiscreteController(make(cid), 1e-3)]  # no limit
    bank = DiscreteControllerBank(dcs)
    saturated = held = 0
    for k in range(2000):
        r = np.full(len(dcs), 0.03 if k > 10 else 0.0)
        theta, q = rng.normal(0.0, 0.02, len(dcs)), rng.normal(0.0, 0.2, len(dcs))
        before = [dc.state for dc in dcs]
        expected = [dc.step(r[i], theta[i], q[i]) for i, dc in enumerate(dcs)]
        got = bank.step(r, theta, q)
        assert got.tolist() == expected  # bit for bit
        assert bank.saturated.tolist() == [dc.saturated for dc in dcs]
        held += sum(b == dc.state and dc.saturated for b, dc in zip(before, dcs))
        saturated += int(bank.saturated.sum())
    for e, dc in enumerate(dcs):
        assert bank.state[: len(dc.state), e].tolist() == list(dc.state)
        assert not bank.state[len(dc.state):, e].any()  # padding stays zero
    assert saturated > 10_000 and held > 1_000  # both saturation and the anti-windup hold were exercised


def _loop_configs():
    """All five controllers, both modes, a 1 deg step at t = 0 and a saturating 3 deg step at 0.5 s."""
    configs = []
    for mode in ("ideal", "realistic"):
        for cid in CONTROLLER_IDS:
            configs.append(step_config(make(cid), ONE_DEG, duration_s=3.0, mode=mode))
            configs.append(step_config(make(cid), THREE_DEG, duration_s=4.0, step_time_s=0.5, mode=mode))
    return configs


@pytest.fixture(scope="module")
def loop_and_batch(ideal, realistic):
    models = {"ideal": ideal, "realistic": realistic}
    configs = _loop_configs()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SaturationWarning)
        loop = [run_episode(c, model=models[c.mode]) for c in configs]
    batch = run_batch(configs, models=[models[c.mode] for c in configs], threads=2)
    return configs, loop, batch


def _assert_metrics_close(a, b):
    for key, expected in b.metrics.to_dict().items():
        got = getattr(a.metrics, key)
        if isinstance(expected, float) and expected != 0.0 and math.isfinite(expected):
            assert got == pytest.approx(expected, rel=METRIC_REL_TOL, abs=0.0), key
        else:
            assert got == expected, key


@pytest.mark.parametrize("i", range(20))
def test_batch_reproduces_the_dm_control_loop(loop_and_batch, i):
    configs, loop, batch = loop_and_batch
    a, b = batch.episode(i), loop[i]
    assert a.control_rate_hz == b.control_rate_hz and a.saturated == b.saturated
    for name in ("t", "delta_cmd"):
        assert np.array_equal(a.signals[name], b.signals[name]), name
    for name in ("theta", "q", "delta"):
        assert a.signals[name].shape == b.signals[name].shape
        assert np.max(np.abs(a.signals[name] - b.signals[name])) <= TRAJECTORY_TOL, name
    _assert_metrics_close(a, b)


def test_the_batch_carries_everything_even_with_the_plane_on_its_end_stop(loop_and_batch):
    """Bit-identical in both modes, with the plane on its end stop (3 deg steps): the batch keeps each
    episode's whole integration state between calls, the solver's warm start included."""
    configs, loop, batch = loop_and_batch
    worst = {}
    for c, b, a in zip(configs, loop, batch.episodes):
        at_stop = bool(np.max(np.abs(b.signals["delta"])) > math.radians(25.0) - 1e-6)
        worst.setdefault((c.mode, at_stop), []).append(np.max(np.abs(a.signals["theta"] - b.signals["theta"])))
    assert ("realistic", True) in worst and ("ideal", True) in worst
    assert max(max(w) for w in worst.values()) == 0.0


def test_logs_from_batch_signals_equal_the_loops_logs(tmp_path, realistic):
    config = step_config(make("i_1st"), ONE_DEG, duration_s=3.0, step_time_s=0.25, mode="realistic")
    loop = run_episode(config, model=realistic, log_path=tmp_path / "loop.mcap")
    batched = run_batch([config], models=realistic).episode(0)
    written = write_episode_log(batched, tmp_path / "batch.mcap", model=realistic)
    a, b = read_run_log(written), read_run_log(loop.log_path)
    assert a.status == b.status == "complete"
    assert np.array_equal(a.time_ns, b.time_ns)
    for name in ("theta", "theta_ref", "q", "delta_cmd", "delta", "error"):
        assert np.max(np.abs(a.signal(name) - b.signal(name))) <= 1e-9, name
    assert a.metadata == b.metadata
    numbers = {k for k, v in b.metrics.items() if isinstance(v, float)}  # reason is text or None
    assert a.metrics.keys() == b.metrics.keys()
    assert {k: a.metrics[k] for k in numbers} == pytest.approx({k: b.metrics[k] for k in numbers}, rel=1e-9)
    assert all(a.metrics[k] == b.metrics[k] for k in b.metrics if k not in numbers)


def test_mixed_batch_equals_each_episode_alone(ideal, realistic):
    """Mixed controllers, gains, rates, durations, step times and modes in one batch; one thread or two;
    split into sub-batches by a small memory bound: each result equals that episode run alone."""
    configs = [
        step_config(make("pd_i", K_d=0.5), ONE_DEG, duration_s=2.0, mode="ideal"),
        step_config(make("i_2nd"), -ONE_DEG, duration_s=1.5, step_time_s=0.3, mode="realistic"),
        step_config(make("pd"), 2 * ONE_DEG, duration_s=2.5, mode="ideal", control_rate_hz=50.0),
        step_config(make("i_pd"), ONE_DEG, duration_s=1.0, mode="realistic", anti_windup=False),
        step_config(make("i_1st"), THREE_DEG, duration_s=2.0, mode="ideal"),
    ]
    models = [ideal if c.mode == "ideal" else realistic for c in configs]
    together = run_batch(configs, models=models, threads=2)
    split = run_batch(configs, models=models, threads=1, max_batch_bytes=1)  # one episode per sub-batch
    for i, c in enumerate(configs):
        alone = run_batch([c], models=models[i], threads=1).episode(0)
        for other in (together.episode(i), split.episode(i)):
            for name, v in alone.signals.items():
                assert np.array_equal(other.signals[name], v), (i, name)
            assert other.metrics == alone.metrics
        assert alone.signals["t"][-1] == pytest.approx(c.duration_s, abs=1e-9)


def _unstable(ideal):
    """The ideal model with a negative pitch damping (-50 N m s/rad): the hull runs away; its pitch rate passes
    100 rad/s near t = 0.12 s."""
    return dataclasses.replace(ideal, xml=re.sub(r'damping="[0-9.e+-]+"', 'damping="-50"', ideal.xml, count=1))


def test_a_diverging_episode_stops_alone_with_its_index_time_and_state(ideal):
    unstable = _unstable(ideal)
    good = step_config(make("pd_i"), ONE_DEG, duration_s=2.0)
    result = run_batch([good, good, good], models=[ideal, unstable, ideal])
    assert set(result.errors) == {1} and result.episodes[1] is None
    message = str(result.errors[1])
    assert re.search(r"episode 1 \(pd_i, ideal mode\) diverged at t = 0\.1\d+ s: pitch rate beyond 100", message)
    assert "theta = " in message and "q = " in message
    with pytest.raises(PhysicsError, match="loop|diverged"):
        run_episode(good, model=unstable)  # the loop stops at the same point
    alone = run_episode(good, model=ideal)
    for i in (0, 2):
        assert np.array_equal(result.episode(i).signals["theta"], alone.signals["theta"])
    with pytest.raises(PhysicsError, match="episode 1"):
        result.raise_for_errors()


def _resetting(realistic):
    """A realistic model whose pitch damping is -1000 N m s: the first step's acceleration is past MuJoCo's
    bound, which warns and resets the data in the middle of a control period."""
    return dataclasses.replace(realistic, xml=re.sub(r'damping="[0-9.e+-]+"', 'damping="-1e3"', realistic.xml, count=1))


def test_a_reset_by_mujoco_is_seen_as_divergence(realistic):
    config = step_config(make("pd_i"), ONE_DEG, duration_s=2.0, mode="realistic")
    result = run_batch([config], models=_resetting(realistic))
    assert re.search(r"diverged at t = 0\.0020 s: MuJoCo reset its state after a warning \(time 0\.001 s", str(result.errors[0]))


def test_a_timestep_the_plane_hinge_cannot_take_is_refused_as_the_loop_refuses_it(ideal):
    # The ideal file's stiff plane follower is unstable above about 4.3 ms (sim.physics.check_timestep).
    coarse = dataclasses.replace(ideal, xml=ideal.xml.replace('timestep="0.001"', 'timestep="0.005"'))
    config = step_config(make("pd_i"), ONE_DEG, duration_s=2.0, control_rate_hz=200.0)
    with pytest.raises(InputError, match=r"^episode 0: the model's timestep 5 ms is past the 4\.3\d* ms") as caught:
        run_batch([config], models=coarse)
    with pytest.raises(InputError) as loop:
        run_episode(config, model=coarse)
    assert str(caught.value).removeprefix("episode 0: ") == str(loop.value)


def test_the_control_chunk_seam_gives_the_open_loop_trajectory_of_mj_step(realistic):
    """The exogenous hook writes into the control chunk before each call; overriding the stern-plane
    command with a fixed sequence must give exactly what mj_step gives for that sequence."""
    config = step_config(make("pd"), ONE_DEG, duration_s=0.5, mode="realistic")
    sequence = 0.3 * np.sin(np.arange(50) / 5.0)

    def override(indices, k, chunk):
        assert indices.tolist() == [0] and chunk.shape == (1, 10, 2)  # stern plane, disturbance
        chunk[:, :, 0] = sequence[k]

    got = run_batch([config], models=realistic, exogenous=override).episode(0)
    m = mujoco.MjModel.from_xml_string(realistic.xml)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    theta = [d.qpos[0]]
    for k in range(50):
        d.ctrl[0] = sequence[k]
        for _ in range(10):
            mujoco.mj_step(m, d)
            theta.append(d.qpos[0])
    assert np.array_equal(got.signals["theta"], np.array(theta))


def test_record_and_keep_signals_bound_what_is_kept(ideal):
    config = step_config(make("i_1st"), ONE_DEG, duration_s=1.0)
    full = run_batch([config], models=ideal).episode(0)
    lean = run_batch([config], models=ideal, record=()).episode(0)
    none = run_batch([config], models=ideal, keep_signals=False).episode(0)
    assert set(lean.signals) == {"t", "theta", "delta_cmd"} and none.signals == {}
    assert lean.metrics == full.metrics == none.metrics


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: run_batch([]), "at least one episode, got 0"),
        (lambda: run_batch([step_config(make("pd"), ONE_DEG)] * 2, models=[None] * 3), "2 episodes but 3 models"),
        (lambda: run_batch([step_config("pd", ONE_DEG)]), "episode 0: controller must be a Controller"),
        (lambda: run_batch([step_config(make("pd"), ONE_DEG, mode="fast")]), "mode must be one of"),
        (lambda: run_batch([step_config(make("pd"), 0.0)]), "episode 0: amplitude_rad must be non-zero"),
        (lambda: run_batch([step_config(make("pd"), ONE_DEG)], threads=0), "threads must be a positive"),
        (lambda: run_batch([step_config(make("pd"), ONE_DEG)], record=("x",)), "cannot record 'x'"),
    ],
)
def test_bad_input_is_one_clear_line(call, message):
    with pytest.raises(InputError, match=re.escape(message)):
        call()


def test_a_model_that_fails_to_compile_is_an_input_error(ideal):
    broken = dataclasses.replace(ideal, xml=ideal.xml.replace("<worldbody>", "<worldbody><bogus/>"))
    with pytest.raises(InputError, match="does not compile"):
        run_batch([step_config(make("pd"), ONE_DEG)], models=broken)


def test_a_model_of_the_other_mode_is_refused(realistic):
    with pytest.raises(InputError, match="episode 0 is in ideal mode but its model was built for realistic"):
        run_batch([step_config(make("pd"), ONE_DEG)], models=realistic)


def test_recorded_sensordata_is_one_step_behind_its_state_so_the_engine_reads_the_state(realistic):
    """Why observations come from the state: the batch's recorded sensordata of substep s is the sensors of
    the state before that substep (computed before integration, as mj_step does), not of the state it
    records for substep s."""
    from mujoco import batch as mj_batch

    m = mujoco.MjModel.from_xml_string(realistic.xml)
    b = mj_batch.Batch(m, nsim=1, nthread=1)
    b.reset(keyframe=np.zeros(1, dtype=int))
    controls = np.zeros((1, 20, m.nu))  # stern-plane command, disturbance moment
    controls[:, :, 0] = 0.2
    full = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
    out = b.rollout(20, controls, record=("sensordata", full))
    pitch_rate = out["sensordata"][0, :, 1]  # sensors: pitch, pitch_rate, stern_plane_angle
    qvel_pitch = out[full][0, :, 1 + m.nq]  # full-physics state: time, qpos, qvel, ...
    assert np.array_equal(pitch_rate[1:], qvel_pitch[:-1]) and not np.array_equal(pitch_rate, qvel_pitch)


# REMUS 100: a vehicle trimmed off zero (nose up, plane off zero, a propeller at its trim thrust). The
# engine starts from its trim keyframe and measures from it as the loop does: the same bits.
REMUS_LEAD = "examples/remus100_controllers.py:Lead"  # stable on REMUS 100's own linear model
REMUS_SCENARIO = ('vehicle = "remus100"\nmode = "realistic"\nduration_s = 3.0\nseed = 2\n[controller]\nid = "tf"\n'
                  "num = [-3.0, -3.0]\nden = [0.05, 1.0]\n[initial]\npitch_deg = 1.5\nrate_deg_s = -2.0\n"
                  '[reference]\nkind = "ramp"\nrate_deg_s = 1.0\nhold_deg = 1.0\n[sensors]\npitch_noise_deg = 0.1\n'
                  "delay_steps = 2\n[disturbance]\nrandom_rms_Nm = 0.05\nsine_Nm = 0.5\nsine_period_s = 1.5\n")


@pytest.fixture(scope="module")
def remus_runs():
    from auvmj import scenario as S
    from auvmj.sim.setup import episode_config, vehicle_model
    from controllers import resolve

    remus = vehicle_model("remus100", None, "realistic")
    lead = resolve.make(REMUS_LEAD, {})
    configs = [step_config(lead, math.radians(a), duration_s=2.0, step_time_s=0.5, mode="realistic")
               for a in (1.0, -6.0)]  # -6 deg: the plane saturates
    configs.append(episode_config(S.loads(REMUS_SCENARIO)))
    models = [remus, remus, None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SaturationWarning)
        batch = run_batch(configs, models=models, threads=2)
        loops = [run_episode(c, model=m) for c, m in zip(configs, models)]
    return remus, configs, batch, loops


@pytest.mark.parametrize("i", range(3))
def test_batch_steps_remus_from_its_trim_as_the_loop_does_bit_for_bit(remus_runs, i):
    remus, configs, batch, loops = remus_runs
    assert remus.trim_pitch_rad != 0.0 and remus.trim_plane_rad != 0.0  # what the test is about
    b, loop = batch.episode(i), loops[i]
    for name in ("t", "theta", "q", "delta", "delta_cmd"):
        assert np.array_equal(b.signals[name], loop.signals[name]), name
    assert b.signals["theta"][0] == (math.radians(1.5) if i == 2 else 0.0)  # from the trim, or [initial]'s pitch
    assert b.saturated == loop.saturated and (b.saturated or i != 1)
    assert b.metrics_dict() == loop.metrics_dict()
    if i == 2:
        for name in ("theta_measured", "q_measured"):
            assert np.array_equal(b.observed[name], loop.observed[name]), name
        assert np.array_equal(b.signals["disturbance"], loop.signals["disturbance"])


def test_batch_refuses_what_only_the_loop_runs_and_the_engines_route_it_there():
    from auvmj import scenario as S
    from auvmj.sim.engines import run_episodes
    from auvmj.sim.setup import build_model, episode_config

    path = Path(__file__).resolve().parents[2] / "scenarios" / "remus100_hold_5m.toml"
    s = dataclasses.replace(S.load(path), duration_s=0.5, transient_s=0.1)
    config, model = episode_config(s), build_model(s)
    with pytest.raises(InputError, match=r"^episode 0: the batched engine does not run depth keeping .*engine = 'loop'$"):
        run_batch([config], models=model)
    (routed,) = run_episodes([config], models=[model])
    assert np.array_equal(routed.observed["depth"], run_episode(config, model=model).observed["depth"])


def test_one_thread_or_two_step_the_loops_bits_and_see_the_same_divergence(ideal, realistic, remus_runs):
    """mujoco.batch.Batch on one thread and on two gives the dm_control loop's bits: a mixed batch whose
    episodes leave at their own ends, the trimmed vehicle; a diverging episode and a reset are named alike
    on both, and the loop fails on the same two."""
    remus, remus_configs, _, _ = remus_runs
    configs = [step_config(make("pd_i"), ONE_DEG, duration_s=0.4, mode="ideal"),
               step_config(make("i_2nd"), THREE_DEG, duration_s=0.6, step_time_s=0.1, mode="realistic"),
               step_config(make("i_pd"), ONE_DEG, duration_s=0.3, mode="realistic"), *remus_configs[:2]]
    models = [ideal, realistic, realistic, remus, remus]
    unstable = _unstable(ideal)
    bad = [step_config(make("pd_i"), ONE_DEG, duration_s=0.3), step_config(make("pd_i"), ONE_DEG, duration_s=0.3),
           step_config(make("pd_i"), ONE_DEG, duration_s=0.3, mode="realistic")]
    bad_models = [ideal, unstable, _resetting(realistic)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SaturationWarning)
        loops = [run_episode(c, model=m) for c, m in zip(configs, models)]
        for threads in (1, 2):
            got = run_batch(configs, models=models, threads=threads)
            for a, b in zip(loops, got.episodes):
                assert all(np.array_equal(a.signals[k], b.signals[k]) for k in ("t", "theta", "q", "delta", "delta_cmd"))
                assert a.metrics_dict() == b.metrics_dict() and a.saturated == b.saturated
            got_bad = run_batch(bad, models=bad_models, threads=threads)
            assert set(got_bad.errors) == {1, 2}
            assert "pitch rate beyond 100" in str(got_bad.errors[1]) and "MuJoCo reset its state" in str(got_bad.errors[2])
            alone = run_episode(bad[0], model=ideal)
            assert np.array_equal(got_bad.episode(0).signals["theta"], alone.signals["theta"])
        for c, m in zip(bad[1:], bad_models[1:]):
            with pytest.raises(PhysicsError):
                run_episode(c, model=m)
