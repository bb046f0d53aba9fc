"""CLI behaviour shared by every command, and the packaging files."""

import io
import logging
import os
import re
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from ionocraft import cli

ROOT = Path(__file__).resolve().parents[1]


def _help(argv):
    buf = io.StringIO()
    with redirect_stdout(buf), pytest.raises(SystemExit):
        cli.main(argv)
    return buf.getvalue()


def _commands():
    return sorted(cli.build_parser()._subparsers._group_actions[0].choices)


def test_every_help_shows_defaults_and_no_rest_markup():
    commands = _commands()
    assert {"fit-model", "demo", "analyze", "mbrl", "reproduce"} <= set(commands)
    for name in ["--help"] + commands:
        text = _help([name] if name == "--help" else [name, "--help"])
        assert "``" not in text and not re.search(r":(func|mod|class|meth):", text), name
    demo = _help(["demo", "--help"])
    assert "(default: 3.0)" in demo and "(default: results/demo)" in demo
    assert "(default: paper) (default" not in demo  # a default the help names is not repeated
    assert "-v, --verbose" in demo and "-q, --quiet" in demo
    mbrl = _help(["mbrl", "--help"])
    flat = " ".join(mbrl.split())
    # the sugar flags name the config key they set and its default, read from the dataclasses
    assert "--horizon N planning horizon H (control steps) (sets planner.horizon; default: 5)" \
        in flat
    assert "(sets model.hidden; default: the --profile's, published: 250)" in flat
    assert "--set KEY=VALUE" in flat
    assert "(default: None)" not in flat
    assert "    ionocraft mbrl --preset paper" in mbrl  # examples keep their layout


def test_help_and_light_commands_do_not_import_torch():
    """`ionocraft --help` and a command that needs no torch build only what they show: the
    other commands appear by name and one-line help, and torch (2-3 s to import) is not
    loaded. The one-line help of each command is its module's HELP, in both parsers."""
    code = ("import sys; from ionocraft import cli\n"
            "for argv in (['--help'], ['--threads', '1', 'lie-table', '--help'], ['-v', 'demo',"
            " '--help'], ['mbrll']):\n"
            "    try: cli.main(argv)\n"
            "    except SystemExit: pass\n"
            "print('torch' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert run.stdout.strip().splitlines()[-1] == "False", run.stdout[-2000:]
    assert "model-based RL trials" in run.stdout  # mbrl listed by its stub
    assert "invalid choice: 'mbrll'" in run.stderr
    full = cli.build_parser()._subparsers._group_actions[0]
    light = cli.build_parser(only="")._subparsers._group_actions[0]
    assert sorted(full.choices) == sorted(light.choices)
    helps = {a.dest: a.help for a in full._choices_actions}
    assert helps == {a.dest: a.help for a in light._choices_actions}
    argv = ["--threads", "2", "-vv", "mbrl", "--robots", "3"]
    assert cli.command_in(argv, full.choices) == "mbrl"
    assert cli.command_in(["--threads", "mbrl"], full.choices) is None  # mbrl is the value
    assert cli.command_in(["-h"], full.choices) is None


def test_strip_rest():
    s = cli.strip_rest("see :func:`ionocraft.models.logs.load_flight_log`, "
                       ":mod:`~ionocraft.models.data` and ``--out``; example::\n")
    assert s == "see ionocraft.models.logs.load_flight_log, data and --out; example:\n"


def _patched(monkeypatch, command, func):
    import importlib

    module = importlib.import_module(f"ionocraft.commands.{command.replace('-', '_')}")
    monkeypatch.setattr(module, "run", func)


@pytest.mark.parametrize("command, hint", [("mbrl", True), ("demo", False)])
def test_ctrl_c_prints_one_line_and_exits_130(monkeypatch, command, hint):
    def interrupted(args):
        raise KeyboardInterrupt

    _patched(monkeypatch, command, interrupted)
    err = io.StringIO()
    with redirect_stderr(err):
        assert cli.main([command]) == 130
    lines = err.getvalue().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"ionocraft {command}: interrupted")
    assert ("run the same command again to resume" in lines[0]) == hint


def test_verbosity_flags_set_the_log_level(monkeypatch):
    seen = {}

    def probe(args):
        log = logging.getLogger("ionocraft.test")
        log.info("info line")
        log.debug("debug line")
        log.warning("warning line")
        seen["columns"] = os.environ.get("COLUMNS")
        return 0

    _patched(monkeypatch, "demo", probe)
    monkeypatch.delenv("COLUMNS", raising=False)
    for argv, want, not_want in [(["demo"], ["warning line"], ["info line"]),
                                 (["-v", "demo"], ["info line"], ["debug line"]),
                                 (["demo", "-vv"], ["debug line"], []),
                                 (["-q", "demo"], [], ["warning line"])]:
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            assert cli.main(argv) == 0
        for w in want:
            assert w in err.getvalue(), argv
        for w in not_want:
            assert w not in err.getvalue(), argv
    # stdout is not a terminal here: rich lays tables out wide instead of cutting them
    assert seen["columns"] == str(cli.PIPE_WIDTH) and "COLUMNS" not in os.environ
    assert not [h for h in logging.getLogger("ionocraft").handlers
                if getattr(h, "_ionocraft_cli", False)]


def test_piped_into_head_ends_quietly():
    code = ("import sys\n"
            "import ionocraft.commands.report as r\n"
            "def run(args):\n"
            "    for i in range(200000):\n"
            "        print('line', i)\n"
            "    return 0\n"
            "r.run = run\n"
            "from ionocraft.cli import main\n"
            "raise SystemExit(main(['report']))\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == cli.EXIT_BROKEN_PIPE
    assert first.startswith(b"line 0") and "Traceback" not in err and "BrokenPipe" not in err


def test_rich_tables_wrap_instead_of_cutting_when_piped():
    """lie-table's widest table piped: every column header survives whole."""
    out = subprocess.run([sys.executable, "-m", "ionocraft", "lie-table", "--trials", "0",
                          "--eps", "0.02"], capture_output=True, text=True, cwd=ROOT,
                         env={k: v for k, v in os.environ.items() if k != "COLUMNS"},
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert "…" not in out.stdout
    assert "ph. 0 stop" in out.stdout


def test_license_and_citation():
    lic = (ROOT / "LICENSE").read_text()
    assert lic.startswith("MIT License") and "2026 ionocraft developers" in lic
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    assert cff["authors"] == [{"name": "ionocraft developers"}]
    ref = cff["references"][0]
    assert ref["title"].startswith("Nonholonomic Yaw Control of an Underactuated Flying Robot")
    assert ref["authors"][0]["family-names"] == "Lambert"


def test_api_reference_builds_from_the_docstrings():
    import runpy

    gen = runpy.run_path(str(ROOT / "docs" / "gen_api.py"))
    text = gen["build"]()
    for module in gen["MODULES"]:
        assert f"\n## {module}\n" in text
    for name in ("load_flight_log", "linearize_ss", "nonlinear_system", "plot_attitude_loop",
                 "IonocraftEnv", "train_dynamics"):
        assert f"### `{name}`" in text, name
    assert "``" not in text.replace("```", "")
    assert (ROOT / "docs" / "api.md").is_file()


def test_reproducibility_page_is_generated_from_the_committed_comparisons():
    """docs/reproducibility.md is what its generator writes from docs/results/kernel_paths
    (no hand-copied numbers), and it names the machine of every table."""
    import runpy

    gen = runpy.run_path(str(ROOT / "docs" / "gen_reproducibility.py"))
    text = gen["build"]()
    assert (ROOT / "docs" / "reproducibility.md").read_text() == text, \
        "docs/reproducibility.md is stale: run python docs/gen_reproducibility.py"
    assert text.count("Measured on: ") >= 1 and "| claim | promise |" in text
