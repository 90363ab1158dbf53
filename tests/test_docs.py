"""The documentation (README.md and docs/*.md) stays true: every fenced block says what it is, every
command and code block is run by a test, TOML shown as content parses, links and the names and paths
the pages cite exist, and every inline ``auvmj ...`` command is one the CLI accepts.

Blocks are marked by their info string: ``sh`` (commands), ``python`` (run as written), ``toml``
(content: parsed here) and ``text`` (output samples). ``RUNS`` names, for each ``sh`` and ``python``
block, the test that runs it: here, or an existing test elsewhere (reused, not repeated). Where a
test runs a shorter form than the page shows, the page shows that form beside the full one.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import math
import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)
KINDS = {"sh", "python", "toml", "text"}


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def blocks(kind: str | None = None) -> list[tuple[str, str, str]]:
    """(page, info string, body) of every fenced block, in page order."""
    out = []
    for page in PAGES:
        for m in FENCE.finditer(page.read_text(encoding="utf-8")):
            if kind is None or m.group(1).strip() == kind:
                out.append((_rel(page), m.group(1).strip(), m.group(2)))
    return out


def block(page: str, starts: str) -> str:
    (body,) = [b for p, _, b in blocks() if p == page and b.startswith(starts)]
    return body


def prose(page: Path) -> str:
    """A page without its fenced blocks, lines joined."""
    return " ".join(FENCE.sub("", page.read_text(encoding="utf-8")).split())


# A block run by hand only, with why (it needs what the test extra does not install): compiled here
NOT_RUN = "not run: it needs torch and stable-baselines3, which the test extra does not install (compiled)"

# (page, the block's first characters) -> the test that runs it ("name" here, or "tests/FILE.py::name")
RUNS = {
    ("README.md", "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && auvmj fidelity"):
        "tests/studies/test_fidelity.py::test_the_main_job_passes_end_to_end",
    ("README.md", "python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]' && pytest -q"):
        "test_the_install_and_test_commands_are_what_ci_runs",
    ("docs/testing.md", "python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]' && pytest -q"):
        "test_the_install_and_test_commands_are_what_ci_runs",
    ("docs/testing.md", "pytest -q tests/studies/test_fidelity.py"): "test_the_testing_page_selects_existing_tests",
    ("docs/loop.md", "import math"): "test_the_physical_loop_example_runs_as_written",
    ("docs/batched-engine.md", "import math"): "test_the_batched_engine_example_runs_as_written",
    ("docs/campaigns.md", "import pyarrow.dataset as ds"): "test_reading_a_campaigns_rows_runs_as_written",
    ("docs/campaigns.md", "import pyarrow.parquet as pq"): "test_reading_a_campaigns_rows_runs_as_written",
    # the Python form of the CLI's --ray (RayBackend joins, run_campaign runs): the CLI's run on a real cluster
    ("docs/ray.md", "from auvmj.campaign.execute import RayBackend"):
        "tests/campaign/test_campaign_ray_join.py::test_a_campaign_on_a_loopback_cluster_without_rays_variable",
    ("docs/campaigns.md", "import tempfile"): "tests/campaign/test_campaign_script.py::test_the_docs_example_runs_as_a_saved_file",
    ("docs/logs.md", "auvmj run --controller i_1st --amplitude-deg 2.5 --step-time 1 --duration 15 --mode realistic"):
        "test_the_log_worth_viewing_is_written_and_replays",
    ("docs/logs.md", "auvmj run --controller i_1st --amplitude-deg 2.5 --step-time 1 --mode realistic --live"):
        "tests/runlog/test_live.py::test_a_client_sees_the_channels_and_receives_the_logged_messages",
    ("docs/logs.md", "auvmj run --scenario scenarios/remus100_depth_change.toml --duration 30 --log logs/remus.mcap"):
        "tests/runlog/test_scenario_logs.py::test_a_vehicle_free_in_heave_logs_its_motion_through_the_water",
    ("docs/scenarios.md", "auvmj run --scenario scenarios/wave_sea_state.toml --controller i_2nd --json"):
        "test_the_wave_scenario_command_runs",
    ("docs/tuning.md", "auvmj tune --on realistic --controller pd_i --controller i_1st --controller i_2nd"):
        "tests/studies/test_tuning_physical.py::test_tune_on_the_vehicle_from_the_cli_reruns_with_auvmj_run_and_exports",
    ("docs/gymnasium.md", "import gymnasium\n"): "tests/test_gym.py::test_the_docs_example_runs_as_written",
    ("docs/identify.md", "cat > trial.toml"): "tests/studies/test_identify.py::test_the_parameters_come_back_within_their_intervals",
    ("docs/identify.md", "auvmj identify trial.mcap"):
        "tests/studies/test_identify.py::test_the_parameters_come_back_within_their_intervals",
    ("docs/identify.md", "auvmj calibrate --num -2.0"): "tests/studies/test_identify.py::test_the_plant_comes_back_within_one_percent",
    ("docs/identify.md", "python - <<'EOF'"): "tests/studies/test_identify.py::test_a_rate_limit_the_command_never_reaches",
    ("docs/gymnasium.md", '"""Stable-Baselines3 on auvmj/Pitch-v0'): NOT_RUN,
    ("docs/vehicle.md", "auvmj calibrate --num -2 --den 1 8 12 --mode realistic --out my_hull.xml"):
        "tests/vehicle/test_vehicle_file.py::test_the_docs_vehicle_file_block_runs_as_written",
    ("docs/remus100.md", "auvmj vehicle remus100"):
        "tests/studies/test_vehicle_question.py::test_the_page_states_each_stability_verdict_the_code_computes",
    ("docs/remus100.md", "auvmj run --vehicle remus100 --controller examples/remus100_controllers.py:Lead"):
        "tests/vehicle/test_registry.py::test_the_docs_lead_on_remus_runs_as_written",
    ("docs/remus100.md", "auvmj campaign campaigns/remus100_speed.toml"):
        "tests/vehicle/test_registry.py::test_the_docs_speed_campaign_at_one_speed",
    ("docs/remus100.md", "auvmj run --scenario scenarios/remus100_hold_5m.toml"):
        "tests/vehicle/test_registry.py::test_the_shipped_depth_scenarios_run_as_the_page_says",
    **{("docs/python-api.md", start): "tests/test_readme_api.py::test_the_readme_python_examples_run_as_written"
       for start in ("import math", "from auvmj.vehicle.calibration import build_model", "from auvmj.sim.batch",
                     "from auvmj import scenario", "import tempfile")},
}


# --- what every page holds ------------------------------------------------------------------------


def test_every_fenced_block_says_what_it_is():
    unmarked = [(p, info, b.splitlines()[0]) for p, info, b in blocks() if info not in KINDS]
    assert not unmarked, f"blocks without one of the info strings {sorted(KINDS)}: {unmarked}"


def test_every_command_and_code_block_has_a_test_that_runs_it():
    runnable = [(p, b) for p, info, b in blocks() if info in ("sh", "python")]
    claimed = {}
    for page, body in runnable:
        keys = [k for k in RUNS if k[0] == page and body.startswith(k[1])]
        assert len(keys) == 1, f"{page}: no test (or more than one) claims the block {body.splitlines()[0]!r}"
        claimed.setdefault(keys[0], 0)
        claimed[keys[0]] += 1
    assert set(RUNS) == set(claimed), f"RUNS names blocks no page holds: {set(RUNS) - set(claimed)}"
    here = globals()
    for (page, start), test in RUNS.items():
        if test == NOT_RUN:
            compile(block(page, start), page, "exec")
    for test in set(RUNS.values()) - {NOT_RUN}:
        if "::" in test:
            file, name = test.split("::")
            assert re.search(rf"^def {name}\(", (ROOT / file).read_text(), re.M), test
        else:
            assert callable(here.get(test)), test


def test_toml_blocks_parse():
    from auvmj.campaign import spec

    shown = blocks("toml")
    assert shown
    for page, _, body in shown:
        data = tomllib.loads(body)
        if "campaign" in data:  # a campaign file as shown is one auvmj reads
            c = spec.loads(body)
            assert c.name == data["campaign"]["name"], page


_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation but '-' and '_' dropped, spaces to '-'."""
    heads = re.findall(r"^#+ (.+)$", FENCE.sub("", page.read_text(encoding="utf-8")), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


def test_links_between_pages_and_to_files_resolve():
    for page in PAGES:
        for target in _LINK.findall(FENCE.sub("", page.read_text(encoding="utf-8"))):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            assert dest.exists(), f"{_rel(page)}: link to {target} (no such file)"
            if anchor:
                assert anchor in _anchors(dest), f"{_rel(page)}: link to {target} (no such heading)"


def test_every_page_is_in_both_indexes_and_the_readme_is_a_short_front_door():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    for page in (ROOT / "docs").glob("*.md"):
        if page.name != "README.md":
            assert f"(docs/{page.name})" in readme and f"({page.name})" in index, page.name
    assert len(readme.splitlines()) <= 250
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", readme):
        assert (ROOT / image).is_file() and (ROOT / image).read_bytes()[:4] == b"\x89PNG", image
    assert (ROOT / "docs" / "images" / "make_images.py").is_file()


_DOTTED = re.compile(r"`((?:auvmj|controllers)(?:\.\w+)+)(?:\(|`)")


def test_the_modules_and_names_the_pages_cite_exist():
    for page in PAGES:
        for dotted in sorted(set(_DOTTED.findall(prose(page)))):
            parts = dotted.split(".")
            for i in range(len(parts), 0, -1):  # the longest importable prefix, then attributes
                try:
                    obj = importlib.import_module(".".join(parts[:i]))
                    break
                except ModuleNotFoundError:
                    continue
            for name in parts[i:]:
                assert hasattr(obj, name), f"{_rel(page)}: `{dotted}`: no {name!r} in {obj!r}"
                obj = getattr(obj, name)


_PATH = re.compile(r"`((?:auvmj|controllers|tests|benchmarks|campaigns|scenarios|examples|models|layouts|docs)"
                   r"/[\w./-]*)`")


def test_the_files_the_pages_cite_exist():
    for page in PAGES:
        for path in sorted(set(_PATH.findall(prose(page))) - {"auvmj/Pitch-v0"}):  # that one is a Gymnasium id
            assert (ROOT / path).exists(), f"{_rel(page)}: `{path}` does not exist"


# Placeholders in inline commands, as a user would fill them in (only parsed, never run)
_FILL = {"ID": "pd_i", "PATH": "x.mcap", "LOG": "x.mcap", "FILE": "x.toml", "SPEC": "x.toml", "DIR": "out",
         "NAME": "x", "N": "1", "S": "1", "PNG": "x.png", "FACTOR": "1", "HOST": "127.0.0.1", "PORT": "0"}


def _inline(prefix: str) -> list[tuple[str, str]]:
    spans = []
    for page in PAGES:
        for span in re.findall(r"`([^`]+)`", prose(page)):
            if span.startswith(prefix):
                spans.append((_rel(page), span.replace("\\|", "|")))
    return spans


def test_every_inline_auvmj_command_is_one_the_cli_accepts():
    from auvmj.cli import build_parser, parse_arguments

    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    parsed = 0
    for page, span in _inline("auvmj "):
        if re.search(r"[\[|]|\.\.\.|COMMAND|--help", span):  # a synopsis, a pipe, an error's form
            continue
        words = span.split()
        if words[1].endswith(":"):  # a message, `auvmj run: error: ...`
            continue
        assert words[1] in commands, f"{page}: `{span}`: no such command"
        if len(words) == 2 or (len(words) == 3 and words[2].startswith("--")):  # named in the prose: it exists
            assert len(words) == 2 or words[2] in commands[words[1]]._option_string_actions, f"{page}: `{span}`"
            continue
        argv = [re.sub(r"\b(" + "|".join(_FILL) + r")\b", lambda m: _FILL[m.group(1)], a)
                for a in shlex.split(span)[1:]]
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                parse_arguments(parser, argv)
        except SystemExit:
            pytest.fail(f"{page}: `{span}` is not a command auvmj accepts: {err.getvalue().strip()}")
        parsed += 1
    assert parsed >= 20


def test_every_script_the_pages_run_exists_with_the_flags_shown():
    spans = _inline("python ")
    assert spans
    for page, span in spans:
        words = span.split()
        if words[1] in ("-c", "-m"):
            continue
        if re.search(r"[A-Z]{2,}", words[1]):  # a placeholder, benchmarks/NAME.py
            continue
        script = ROOT / words[1]
        assert script.is_file(), f"{page}: `{span}`"
        source = script.read_text(encoding="utf-8")
        for flag in re.findall(r"--[\w-]+", span):
            assert f'"{flag}"' in source, f"{page}: `{span}`: {words[1]} has no {flag}"


# --- the blocks run here --------------------------------------------------------------------------


def test_the_install_and_test_commands_are_what_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text()
    (test_line,) = [b for p, _, b in blocks("sh") if p == "README.md" and "'.[test]'" in b]
    assert "pip install -e '.[test]' && pytest -q" in test_line
    assert test_line.split(" && ", 2)[2].strip() in ci.splitlines()  # the install and test, verbatim
    assert block("docs/testing.md", "python3 -m venv") == test_line
    sh = [b for p, info, b in blocks() if p == "README.md" and info != "text"]
    assert sh[1] == test_line and "auvmj fidelity" in sh[0]  # the two commands come first


def test_the_testing_page_selects_existing_tests():
    # run as a selection, not as a nested suite: each file named exists, and -k matches a test in it
    for line in block("docs/testing.md", "pytest -q tests/studies/test_fidelity.py").splitlines():
        words = shlex.split(line)
        files = [w for w in words if w.startswith("tests/")]
        for f in files:
            assert (ROOT / f).is_file(), line
        if "-k" in words:
            key = words[words.index("-k") + 1]
            assert any(re.search(rf"^def test\w*{key}", (ROOT / f).read_text(), re.M) for f in files), line
        if "--durations=40" in words:
            assert words[:2] == ["pytest", "-q"]


def _exec(code: str, cwd: Path, monkeypatch) -> str:
    monkeypatch.chdir(cwd)
    monkeypatch.syspath_prepend(str(ROOT))  # controllers, as from the repository root
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "<docs block>", "exec"), {"__name__": "__docs__"})
    return out.getvalue()


def _stored_metrics(log: Path) -> dict:
    """A run log's stored metrics, as ``auvmj replay --json`` reads them back."""
    from auvmj.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["replay", str(log), "--json"]) == 0
    replayed = json.loads(out.getvalue())
    assert replayed["status"] == "complete"
    return replayed["stored"]


def test_the_physical_loop_example_runs_as_written(tmp_path, monkeypatch):
    (tmp_path / "logs").mkdir()
    out = _exec(block("docs/loop.md", "import math"), tmp_path, monkeypatch)
    overshoot, settling, saturated = out.split()
    stored = _stored_metrics(tmp_path / "logs" / "i_1st_realistic.mcap")
    assert float(overshoot) == stored["overshoot_pct"] and saturated == "False"
    assert float(settling) == stored["settling_time_s"]


def test_the_batched_engine_example_runs_as_written(tmp_path, monkeypatch):
    (tmp_path / "logs").mkdir()
    shown = block("docs/batched-engine.md", "import math")
    shorter = shown.replace("step_time_s=0.5)", "step_time_s=0.5, duration_s=3.0)")  # as the page says
    assert shorter != shown
    out = _exec(shorter, tmp_path, monkeypatch).splitlines()
    assert [line.split()[0] for line in out] == [str(i) for i in range(8)]  # eight episodes, none diverged
    assert _stored_metrics(tmp_path / "logs" / "batch0.mcap")["settling_time_s"] == float(out[0].split()[1])


def test_reading_a_campaigns_rows_runs_as_written(tmp_path, monkeypatch):
    """Each one-liner on a real campaign's rows (the page's own campaign, 1 draw, 2 s episodes); a
    reader not installed here (pandas, DuckDB are not auvmj's dependencies) is compiled only."""
    from auvmj.campaign import spec
    from auvmj.campaign.execute import LocalBackend, run_campaign

    shown = block("docs/campaigns.md", "[campaign]")
    campaign = spec.loads(shown.replace("samples = 200", "samples = 1")
                          .replace('mode = "realistic"', 'mode = "realistic"\nduration_s = 2.0'))
    run_campaign(campaign, tmp_path / "DIR", LocalBackend(workers=1), progress=False)
    ran = 0
    for line in block("docs/campaigns.md", "import pyarrow.dataset as ds").splitlines():
        code = line.split("  #")[0]
        module = re.match(r"import (\w+)", code).group(1)
        try:
            importlib.import_module(module)
        except ModuleNotFoundError:
            compile(code, "<docs block>", "exec")
            continue
        namespace: dict = {}
        monkeypatch.chdir(tmp_path)
        exec(compile(code, "<docs block>", "exec"), namespace)
        ran += 1
        if "t" in namespace:
            assert namespace["t"].num_rows == len(campaign.controllers) * 3  # 3 grid points, 1 draw each
    assert ran >= 1
    # the units of the columns, as the page prints them (Arrow field metadata)
    units: dict = {}
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("builtins.print", lambda value: units.update(value))
    exec(compile(block("docs/campaigns.md", "import pyarrow.parquet as pq"), "<docs block>", "exec"), {})
    assert units["settling_time_s"] == "s" and units["overshoot_pct"] == "%"


def test_the_log_worth_viewing_is_written_and_replays(tmp_path, monkeypatch, capsys):
    from auvmj.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "logs").mkdir()
    argv = shlex.split(block("docs/logs.md", "auvmj run --controller i_1st --amplitude-deg 2.5 --step-time 1 "
                                             "--duration 15"))[1:]
    assert main(argv) == 0
    assert main(["replay", "logs/view.mcap", "--json"]) == 0
    out = capsys.readouterr().out
    replayed = json.loads(out[out.index("{"):])
    assert replayed["status"] == "complete" and replayed["stored"]["settled"]
    # the signal logged at 100 Hz gives the settling time stored from the 1 kHz physics, to a sample
    assert replayed["stored"]["settling_time_s"] == pytest.approx(replayed["recomputed"]["settling_time_s"],
                                                                  abs=0.01)


def test_the_wave_scenario_command_runs(monkeypatch, capsys):
    """The page's command, shortened by ``--duration 20`` (the scenario holds 120 s)."""
    from auvmj.cli import main

    monkeypatch.chdir(ROOT)
    argv = shlex.split(block("docs/scenarios.md", "auvmj run --scenario scenarios/wave_sea_state.toml"))[1:]
    assert main([*argv, "--duration", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"]["duration_s"] == 20.0 and out["scenario"]["disturbance"]
    assert math.isfinite(out["metrics"]["rms_error_deg"]) and out["metrics"]["rms_error_deg"] > 0.0


def test_the_images_can_be_remade(tmp_path):
    """``docs/images/make_images.py`` (the rendered run only, small; skipped without an OpenGL backend)."""
    probe = "import mujoco; mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).close()"
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    if not any(subprocess.run([sys.executable, "-c", probe], env={**env, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl},
                              capture_output=True).returncode == 0 for gl in ("egl", "osmesa")):
        pytest.skip("no OpenGL backend (MUJOCO_GL=egl or osmesa) on this machine")
    done = subprocess.run([sys.executable, str(ROOT / "docs" / "images" / "make_images.py"), "--only", "run",
                           "--out-dir", str(tmp_path), "--size", "160x100"], env=env, capture_output=True, text=True,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"
