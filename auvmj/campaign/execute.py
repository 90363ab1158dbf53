"""Running a campaign's batches on a backend: a local process pool, or a Ray cluster.

A batch is a fixed range of episode numbers (:meth:`Campaign.batch`), so what a batch computes
depends on nothing but the spec: :func:`batch_rows` is a pure function of (campaign, batch), and a
batch run twice (a retry) gives the same rows. The driver (:func:`run_campaign`) writes a part file
only when a batch's rows come back whole, so every episode lands exactly once however often a batch
is retried. It refuses a campaign of more than ``max_episodes`` (10^8) episodes before anything
is written.

A backend has one method, ``run(campaign, batches, threads)``, taking batch numbers from an
iterable as it needs them (at most a few per worker in flight: memory does not grow with the
campaign) and yielding ``(batch number, rows)`` as batches finish, in any order:

- :class:`LocalBackend`: ``workers`` spawned processes (``concurrent.futures``); a worker that dies
  (killed, out of memory) breaks the pool, and the batches in flight are submitted again to a new
  pool, each at most :data:`MAX_ATTEMPTS` times. When no batch ever came back, the workers may be
  unable to start at all (``spawn`` re-imports the main module: a script without the
  ``if __name__ == "__main__":`` guard, or one that fails on import): :func:`worker_start_failure`
  finds the workers' own error, and the campaign stops with it.
- :class:`RayBackend`: one Ray task per batch with ``max_retries`` (Ray re-runs a task whose worker
  died), results streamed with ``ray.wait`` as they finish. Joining is bounded in time and
  interruptible (:func:`join`). The job's runtime environment ships what a node may lack
  (:func:`runtime_env`): the ``auvmj`` and ``controllers`` packages, and each controller file of
  the campaign as the module :func:`controllers.resolve.module_name` names, which a worker imports
  in place of the path (so it runs the driver's copy of the file).

Episodes of the linear controllers of a batch run together on the batched engine; an episode of a
Python law (:class:`controllers.PythonController`) runs on its own in the dm_control loop
(:func:`auvmj.sim.episode.run_episode`), as the batched engine steps linear laws only. An episode
that cannot run is its own ``error`` row: a value the vehicle refuses, or the user's controller
code raising (auvmj's :class:`~auvmj.errors.AuvmjError`, which the controllers' guard makes of a
user's exception, or any exception whose traceback passes through the controller's file); any
other exception is a fault of auvmj and stops the campaign.

Each worker process keeps the vehicles it built (:data:`_MODELS`, keyed by mode, [plant] and
[servo]): calibrating and compiling one costs milliseconds, a large share of a short episode.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Iterable, Iterator
from typing import Any

from auvmj.campaign.results import METRICS, ResultsDir
from auvmj.campaign.spec import MAX_EPISODES, Campaign
from auvmj.errors import AuvmjError, InputError, PhysicsError
from auvmj.outputs import raise_lost_signal

MAX_ATTEMPTS = 3
_MODELS: dict[tuple, Any] = {}  # this process's vehicles, built once each


def _model(s):
    key = (s.vehicle, s.cruise_speed_m_s, s.mode, s.plant, s.servo)
    if key not in _MODELS:
        from auvmj.sim.setup import build_model

        try:
            _MODELS[key] = build_model(s)
        except InputError as exc:
            _MODELS[key] = exc
    got = _MODELS[key]
    if isinstance(got, InputError):
        raise got
    return got


def _linear_stable(controller, model) -> bool | None:
    """The vehicle's plant with the controller's law (the check ``auvmj run`` makes before a run);
    None for a Python law, which has no linear law."""
    from auvmj.linear.closed_loop import loop_stability

    return loop_stability(model.plant, controller).stable if controller.linear else None


def _metric_values(metrics: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for m in METRICS:
        v = metrics.get(m)
        out[m] = None if isinstance(v, float) and not math.isfinite(v) else v
    return out


def batch_rows(campaign: Campaign, episodes: Iterable[int], threads: int = 1) -> list[dict[str, Any]]:
    """The rows of ``episodes``: the linear controllers' together on the batched engine
    (auvmj.sim.batch), a Python law's (and depth keeping's, waves through the flow's) one at a time in the
    dm_control loop."""
    from auvmj.sim.batch import loop_only, run_batch
    from auvmj.sim.setup import episode_config

    rows: dict[int, dict[str, Any]] = {}
    runnable = []  # (episode, config, model)
    laws = []  # (episode, config, model) of Python laws and what else only the loop runs
    for e in episodes:
        d = campaign.draw(e)
        row: dict[str, Any] = {"episode": e, "controller": d.controller, "seed": d.seed, **d.values,
                               "status": "error", "message": None}
        rows[e] = row
        try:
            s = campaign.scenario(d)
            model = _model(s)
            config = episode_config(s)
            row["step_rad"] = config.amplitude_rad  # the step the metrics are relative to
            row["linear_stable"] = _linear_stable(config.controller, model)
            # campaigns never refuse an unstable loop: it is run, and recorded as what the hull did
            # the batched engine takes linear controllers (but not what only the loop runs: batch.loop_only)
            (runnable if config.controller.linear and loop_only(config, model) is None else laws).append(
                (e, dataclasses.replace(config, allow_unstable=True), model))
        except Exception as exc:  # noqa: BLE001 - ours or the user's controller's (_episode_error)
            row["message"] = _episode_error(exc, campaign, d.controller)
            row["passed"] = False if campaign.criteria else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # saturation and the like are recorded in the row, not printed
        outcomes = _run(run_batch, runnable, threads) + [_run_law(campaign, e, config, model)
                                                         for e, config, model in laws]
    for (e, _, _), (episode, error) in zip(runnable + laws, outcomes):
        row = rows[e]
        if episode is not None:
            row.update(_metric_values(episode.metrics_dict()), saturated=episode.saturated, status="ok")
            if row.get("itae") is not None and row.get("step_rad"):
                row["itae_normalised"] = row["itae"] / abs(row["step_rad"])  # rad s^2 / rad
            row["passed"] = campaign.passed(row)
        elif isinstance(error, PhysicsError):
            row.update(status="diverged", message=str(error), passed=False if campaign.criteria else None)
        else:
            row["message"] = str(error) if isinstance(error, AuvmjError) else _episode_error(
                error, campaign, rows[e]["controller"])
        if row["status"] == "error" and campaign.criteria:
            row["passed"] = False
    return [rows[e] for e in sorted(rows)]


def _run(run_batch, runnable, threads) -> list[tuple[Any, Exception | None]]:
    """(episode, None) or (None, error) per runnable episode; an episode the engine refuses is an error alone."""
    if not runnable:
        return []
    try:
        result = run_batch([c for _, c, _ in runnable], models=[m for _, _, m in runnable], threads=threads,
                           record=("theta", "delta"), keep_signals=True)  # delta: the tracking and actuator figures
    except AuvmjError as exc:  # a value the engine refuses (PhysicsError: the episode diverged)
        if len(runnable) == 1:
            return [(None, exc)]
        return [out for item in runnable for out in _run(run_batch, [item], threads)]
    return [(ep, result.errors.get(i)) for i, ep in enumerate(result.episodes)]


def _run_law(campaign: Campaign, episode: int, config, model) -> tuple[Any, Exception | None]:
    """(episode, None) or (None, error) of one Python law's episode in the dm_control loop."""
    from auvmj.sim.episode import run_episode

    try:
        return run_episode(config, model=model), None
    except AuvmjError as exc:  # PhysicsError: it diverged; InputError: a value it or the vehicle refused
        return None, exc
    except Exception as exc:  # noqa: BLE001 - the user's law raised: that episode's error row
        if _user_code_raised(exc, campaign, campaign.draw(episode).controller):
            return None, exc
        raise


def _controller_files(campaign: Campaign, controller: str) -> set[str]:
    """The files of the user's code behind ``controller``: its file, or its package's directory."""
    import importlib

    from controllers import resolve

    parts = resolve.split(campaign.reference(controller))
    if parts is None:
        return set()
    where, _ = parts
    if resolve.is_file_reference(where):
        return {os.path.realpath(where)}
    try:
        module = importlib.import_module(where)
    except Exception:  # noqa: BLE001 - it imported when the spec was read
        return set()
    return {os.path.realpath(module.__file__)} if getattr(module, "__file__", None) else set()


def _user_code_raised(exc: BaseException, campaign: Campaign, controller: str) -> bool:
    """Whether the traceback of ``exc`` passes through the user's controller code (then it is the user's
    error, that episode's ``error`` row, not a fault of auvmj that must stop the campaign)."""
    files = _controller_files(campaign, controller)
    tb = exc.__traceback__
    while tb is not None:
        if os.path.realpath(tb.tb_frame.f_code.co_filename) in files:
            return True
        tb = tb.tb_next
    return False


def _episode_error(exc: Exception, campaign: Campaign, controller: str) -> str:
    """The ``message`` of an episode that could not run: auvmj's errors (a value the vehicle refuses,
    a user's law reported by the controllers' own checks) as they are, an exception raised in the
    user's controller code as ``controller: TYPE: message``; anything else is a fault of auvmj and
    stops the campaign."""
    if isinstance(exc, AuvmjError):
        return str(exc)
    if _user_code_raised(exc, campaign, controller):
        return f"{controller} raised {type(exc).__name__}: {_one_line(exc)}"
    raise exc


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:500] if text else type(exc).__name__


def _worker_batch(campaign: Campaign, batch: int, threads: int) -> tuple[int, list[dict[str, Any]]]:
    return batch, batch_rows(campaign, campaign.batch(batch), threads)


class LocalBackend:
    """``workers`` processes on this machine (default: its cores)."""

    def __init__(self, workers: int | None = None) -> None:
        from auvmj.sim.batch import default_threads

        self.workers = default_threads() if workers is None else workers
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise InputError(f"--workers {workers!r}: expected a whole number >= 1")

    def run(self, campaign: Campaign, batches: Iterable[int], threads: int) -> Iterator[tuple[int, list]]:
        """``batches`` taken as they are needed: at most two per worker in flight, so memory is bounded
        whatever their number. A pool that breaks (a worker killed) has its batches in flight run again on
        a new pool; a pool whose workers cannot even start (their start-up re-imports the main module,
        and that fails) stops the campaign with the workers' own error (:func:`worker_start_failure`)."""
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        from concurrent.futures.process import BrokenProcessPool

        context = multiprocessing.get_context("spawn")
        source = iter(batches)
        again: list[int] = []  # batches that were in flight when a pool broke
        attempts: dict[int, int] = {}  # of the batches in flight or to run again
        returned = False
        while True:
            pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
            futures: dict[Any, int] = {}
            broken = False
            try:
                while True:
                    while not broken and len(futures) < 2 * self.workers:
                        b = again.pop(0) if again else next(source, None)
                        if b is None:
                            break
                        attempts[b] = attempts.get(b, 0) + 1
                        if attempts[b] > MAX_ATTEMPTS:
                            raise AuvmjError(f"batch {b} failed {MAX_ATTEMPTS} times (its worker died each time)")
                        try:
                            futures[pool.submit(_worker_batch, campaign, b, threads)] = b
                        except BrokenProcessPool:
                            attempts[b] -= 1
                            again.append(b)
                            broken = True
                    if not futures:
                        break
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for f in done:
                        b = futures.pop(f)
                        try:
                            result = f.result()
                        except BrokenProcessPool:
                            again.append(b)
                            broken = True
                            continue
                        attempts.pop(b, None)
                        returned = True
                        yield result
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
            if not broken:
                return
            if not returned:  # not one batch came back: can a worker start at all?
                why = worker_start_failure()
                if why is not None:
                    raise InputError(f"the campaign's worker processes cannot start: {why.removeprefix('auvmj: ')}")
            again.sort()


_START_CHECK = """
import pickle, sys
from multiprocessing import process, spawn
data = pickle.load(sys.stdin.buffer)
process.current_process()._inheriting = True  # as a spawned worker while it prepares
spawn.prepare(data)
"""


def worker_start_failure() -> str | None:
    """Why a spawned worker process cannot start, or None when it can: what a worker does before it
    runs anything (re-import this program's main module, as multiprocessing's ``spawn`` does), done
    in a child whose error output is kept; its last line (the exception) is the reason."""
    import pickle
    import subprocess
    from multiprocessing import spawn

    data = spawn.get_preparation_data("auvmj-worker-check")
    data["authkey"] = bytes(data["authkey"])  # multiprocessing refuses to pickle its AuthenticationString
    try:
        done = subprocess.run([spawn.get_executable(), "-c", _START_CHECK], input=pickle.dumps(data),
                              capture_output=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if done.returncode == 0:
        return None
    lines = [line.strip() for line in done.stderr.decode(errors="replace").splitlines() if line.strip()]
    return lines[-1] if lines else f"a worker exits with status {done.returncode} while it starts"


GUARD_MESSAGE = ("a worker process ran the campaign again while it started (multiprocessing's 'spawn' re-imports "
                 "the main module, and the campaign is started at its top level): put the code that starts it under "
                 "`if __name__ == \"__main__\":`")


def refuse_in_worker_start() -> None:
    """Stop a spawned worker that is importing the main module and reached a campaign's start (a script
    without the ``if __name__ == "__main__":`` guard): one line, not a traceback per worker; the driver
    reports it (:func:`worker_start_failure`)."""
    import multiprocessing

    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise SystemExit(f"auvmj: {GUARD_MESSAGE}")


RAY_TIMEOUT_S = 30.0  # default time to join a cluster
_LOOPBACK_VARIABLE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray keeps 127.0.0.1 (physics-facts.md, Ray)
SCRATCH_PREFIX = "auvmj-ray-"


class RayBackend:
    """Ray tasks on a running cluster (``auto`` or ``ray start --head``'s address), or one already joined.

    Joining the cluster starts this driver's Ray job; with ``campaign`` the job's runtime
    environment ships what the campaign needs (:func:`runtime_env`; Ray uploads local packages and
    files for a job, not for single tasks). A driver that has joined already (``ray.init`` called by
    the caller) keeps its own runtime environment: pass it ``runtime_env(campaign, scratch)`` there
    for nodes without auvmj or the controller files.

    Joining takes at most ``timeout_s`` (:func:`join`): then one :class:`InputError` naming the
    address and the likely cause. A loopback address works as given (Ray would rewrite it to the
    machine's address unless ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, which is set for this driver).
    """

    def __init__(self, address: str, campaign: Campaign | None = None, *, timeout_s: float = RAY_TIMEOUT_S) -> None:
        self.ray = join(address, campaign, timeout_s=timeout_s)

    def run(self, campaign: Campaign, batches: Iterable[int], threads: int) -> Iterator[tuple[int, list]]:
        """``batches`` submitted as they are needed: a bounded number of tasks in flight (twice the
        cluster's CPUs), so memory is bounded whatever their number."""
        ray = self.ray
        task = ray.remote(max_retries=MAX_ATTEMPTS, num_cpus=threads)(_worker_batch)
        spec = ray.put(campaign)
        limit = max(2, 2 * int(ray.cluster_resources().get("CPU", 1) // max(threads, 1)))
        source = iter(batches)
        waiting: list = []
        while True:
            while len(waiting) < limit:
                b = next(source, None)
                if b is None:
                    break
                waiting.append(task.remote(spec, b, threads))
            if not waiting:
                return
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref in done:
                yield ray.get(ref)


def _host_port(address: str) -> tuple[str, int] | None:
    host, sep, port = address.strip().rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return host, int(port)


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _auto_address() -> str | None:
    """The address ``ray.init(address="auto")`` would join: $RAY_ADDRESS, or the local cluster Ray
    recorded in its temporary directory's ``ray_current_cluster``."""
    if os.environ.get("RAY_ADDRESS"):
        return os.environ["RAY_ADDRESS"]
    root = os.environ.get("RAY_TMPDIR", "/tmp/ray")
    try:
        with open(os.path.join(root, "ray_current_cluster")) as f:
            return f.read().strip() or None
    except OSError:
        return None


def _token_found() -> bool:
    """Whether this driver has a Ray token (``ray get-auth-token --generate`` writes ~/.ray/auth_token)."""
    if os.environ.get("RAY_AUTH_TOKEN"):
        return True
    path = os.environ.get("RAY_AUTH_TOKEN_PATH") or os.path.join(os.path.expanduser("~"), ".ray", "auth_token")
    return os.path.isfile(path)


def _reachable(host: str, port: int, deadline: float) -> str | None:
    """None once ``host:port`` accepts a TCP connection before ``deadline`` (time.monotonic), else the
    last reason. Waits in short steps, so SIGINT and SIGTERM interrupt it at once."""
    import socket
    import time

    why = "no answer"
    while True:
        raise_lost_signal()
        left = deadline - time.monotonic()
        if left <= 0:
            return why
        try:
            with socket.create_connection((host, port), timeout=min(1.0, max(left, 0.05))):
                return None
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
        time.sleep(min(0.25, max(deadline - time.monotonic(), 0)))


def _clean_stale_scratch() -> None:
    """Remove the scratch directories of auvmj drivers that are gone (killed while joining)."""
    import shutil
    import tempfile

    root = tempfile.gettempdir()
    try:
        names = os.listdir(root)
    except OSError:
        return
    for name in names:
        pid = name[len(SCRATCH_PREFIX):].split("-")[0]
        if not name.startswith(SCRATCH_PREFIX) or not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(os.path.join(root, name), ignore_errors=True)
        except OSError:  # alive (another user's): leave it
            pass


def join(address: str, campaign: Campaign | None = None, *, timeout_s: float = RAY_TIMEOUT_S):
    """Join the Ray cluster at ``address`` within ``timeout_s`` seconds; the ``ray`` module.

    First the address must accept a connection (waited for in short steps: Ctrl-C and SIGTERM stop it
    at once), then ``ray.init`` must return, waited for likewise (it runs in a thread: Ray's own
    retries ignore signals). A failure is one :class:`InputError` naming the address and the likely
    cause. The scratch directory holding the controller files for the job's runtime environment
    exists only while ``ray.init`` uploads them, and is named by this process's id, so one left by a
    killed driver is removed by the next (:func:`_clean_stale_scratch`)."""
    import logging
    import shutil
    import sys
    import tempfile
    import threading
    import time

    if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s > 0):
        raise InputError(f"--ray-timeout {timeout_s!r}: expected a number of seconds > 0")
    already = sys.modules.get("ray")
    if already is not None and getattr(already, "is_initialized", lambda: False)():
        return already  # the caller joined: its cluster and runtime environment
    given = address
    target = _auto_address() if address == "auto" else address
    if target is None:
        raise InputError("--ray auto: no running Ray cluster found on this machine ($RAY_ADDRESS unset, none "
                         "recorded by `ray start`); start one (docs/ray.md) or give its address")
    bare = target.removeprefix("ray://")  # Ray Client's address, probed as its host and port
    hp = None if "://" in bare else _host_port(bare)
    if hp is None:
        raise InputError(f"--ray {given}: expected auto or HOST:PORT (the address `ray start --head` prints)")
    host, port = hp
    loopback = _is_loopback(host)
    if loopback:
        os.environ.setdefault(_LOOPBACK_VARIABLE, "0")
    if _token_found():
        os.environ.setdefault("RAY_AUTH_MODE", "token")  # what a Ray 2.60 driver needs to send its token
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs Ray: pip install 'auvmj[ray]'") from None
    if ray.is_initialized():
        return ray
    if loopback and os.environ.get(_LOOPBACK_VARIABLE) == "0":
        # Ray read the variable when it was imported; a caller that imported it before us gets it too
        constants = getattr(getattr(ray, "_private", None), "ray_constants", None)
        if constants is not None and hasattr(constants, "ENABLE_RAY_CLUSTER"):
            constants.ENABLE_RAY_CLUSTER = False
    where = f"--ray {given}" + (f" ({host}:{port})" if given == "auto" else "")
    deadline = time.monotonic() + timeout_s
    why = _reachable(host, port, deadline)
    if why is not None:
        hint = (f"start it with `{_LOOPBACK_VARIABLE}=0 ray start --head --node-ip-address {host} --port {port}` "
                "(after `ray get-auth-token --generate` once; docs/ray.md)") if loopback else \
            "check the address and that this machine can reach it (docs/ray.md)"
        raise InputError(f"{where}: no Ray cluster answers there within {timeout_s:g} s ({why}): {hint}")
    _clean_stale_scratch()
    scratch = tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-")
    outcome: dict[str, BaseException | None] = {}

    # Ray's C++ core worker logs its connection retries (rpc_client.h warnings) to this process's stderr,
    # before auvmj's one line; errors only, unless the user set the level (RAY_BACKEND_LOG_LEVEL, Ray's own)
    os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "error")

    def init() -> None:
        try:
            env = None if campaign is None else runtime_env(campaign, scratch)
            ray.init(address=target, include_dashboard=False, log_to_driver=False, runtime_env=env,
                     logging_level=logging.ERROR)
            outcome["error"] = None
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            outcome["error"] = exc

    thread = threading.Thread(target=init, name="auvmj-ray-join", daemon=True)
    try:
        thread.start()
        while thread.is_alive() and time.monotonic() < deadline:
            raise_lost_signal()
            thread.join(0.1)
    finally:  # uploaded by ray.init, or given up on (a join still running in its thread is abandoned)
        shutil.rmtree(scratch, ignore_errors=True)
    if "error" not in outcome:
        causes = "the cluster's address is not what it was started with (a cluster started on 127.0.0.1 " \
                 f"without {_LOOPBACK_VARIABLE}=0 listens on the machine's address: restart it with the variable, " \
                 "docs/ray.md), or the port is not a Ray cluster's"
        raise InputError(f"{where}: the address answers but joining did not finish within {timeout_s:g} s; "
                         f"likely {causes}")
    error = outcome["error"]
    if isinstance(error, InputError):
        raise error
    if error is not None:
        text = " ".join(str(error).split()) or type(error).__name__
        if type(error).__name__ == "AuthenticationError" or "token" in text.lower():
            whose = "this driver has none" if not _token_found() else "this driver's is not the cluster's"
            raise InputError(f"{where}: the cluster wants an authentication token and {whose}: copy "
                             "the head node's `ray get-auth-token` into ~/.ray/auth_token (or point "
                             "RAY_AUTH_TOKEN_PATH at it); a cluster started with RAY_AUTH_MODE=disabled "
                             "needs that here too")
        raise InputError(f"{where}: cannot join the cluster: {text[:300]}")
    return ray


def runtime_env(campaign: Campaign, scratch: str) -> dict[str, Any]:
    """What the campaign's Ray tasks need on a node that may have none of it, as Ray's runtime_env:
    ``py_modules`` with the ``auvmj`` and ``controllers`` packages, the top-level package of each
    ``package.module:Class`` controller, and each controller file copied into ``scratch`` as the
    module :func:`controllers.resolve.module_name` names (what a worker imports for that path).
    Third-party dependencies (numpy, mujoco, dm_control) must be installed on the nodes."""
    import importlib
    import shutil

    import auvmj
    import controllers
    from controllers import resolve

    def directory(package) -> str:  # a package's one directory, or a module's file
        paths = list(getattr(package, "__path__", []))
        if len(paths) > 1 or (not paths and not getattr(package, "__file__", None)):
            raise InputError(f"controller package {package.__name__!r} cannot be shipped to Ray: it is not one "
                             "directory or file (a namespace package); install it on the nodes")
        return paths[0] if paths else package.__file__

    modules = [directory(auvmj), directory(controllers)]
    for ref in campaign.references:
        parts = resolve.split(ref)
        if parts is None:
            continue
        where, _ = parts
        if resolve.is_file_reference(where):
            copy = os.path.join(scratch, resolve.module_name(where) + ".py")
            if copy not in modules:  # one file may hold several of the campaign's classes
                shutil.copyfile(where, copy)
                modules.append(copy)
        else:
            top = directory(importlib.import_module(where.split(".")[0]))
            if top not in modules:
                modules.append(top)
    return {"py_modules": modules, "excludes": ["__pycache__", "*.pyc"]}


def run_campaign(campaign: Campaign, out: str | os.PathLike, backend, *, threads: int = 1, resume: bool = False,
                 progress: bool = True, source: str = "", max_episodes: int = MAX_EPISODES) -> ResultsDir:
    """Run the batches not yet in ``out`` on ``backend``, a part file per finished batch. A campaign
    of more than ``max_episodes`` episodes is refused before anything is written."""
    refuse_in_worker_start()
    campaign.check_size(max_episodes)
    results = ResultsDir(out)
    finished = results.open(campaign, resume=resume, source=source)
    todo = (b for b in range(campaign.batch_count) if b not in finished)  # taken as the backend needs them
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=campaign.episodes, initial=sum(len(campaign.batch(b)) for b in finished), unit="episode",
                   desc=campaign.name, dynamic_ncols=True, disable=None)
    try:
        if len(finished) < campaign.batch_count:
            for batch, rows in backend.run(campaign, todo, threads):
                results.write(campaign, batch, rows)
                if bar is not None:
                    bar.update(len(rows))
    finally:
        if bar is not None:
            bar.close()
    return results
