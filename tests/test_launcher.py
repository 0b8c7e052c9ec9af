"""The ``mpr`` launcher: Ctrl-C while the command line imports, or in a command, exits 130 with
the one ``interrupted`` line and no traceback; the launcher itself imports nothing heavy."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from collections.abc import Callable
from importlib import metadata

import pytest
import typer

import mpr.cli
from mpr import launcher
from mpr.cli.apps import MprTyper
from mpr.cli.common import reports_errors

# Importing ``mpr.cli`` stops in a finder that says so on stdout and sleeps: SIGINT then lands
# in the middle of the import, every time.
SLOW_IMPORT = textwrap.dedent(
    """
    import sys, time

    class SlowCli:
        def find_spec(self, name, path=None, target=None):
            if name == "mpr.cli":
                print("importing", flush=True)
                time.sleep(60)
            return None

    sys.meta_path.insert(0, SlowCli())
    sys.argv = ["mpr", "--help"]
    """
)

STARTS = {
    "launcher": "from mpr.launcher import main\nmain()\n",
    "python -m mpr": "import runpy\nrunpy.run_module('mpr', run_name='__main__')\n",
    "unguarded": "from mpr.cli import main\nmain()\n",
}


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt_while_importing(start: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_IMPORT + STARTS[start]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a test run started in the background (`make test &`) ignores SIGINT, and Python
        # keeps an ignored SIGINT ignored: the child gets the default disposition back
        preexec_fn=_default_sigint,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "importing"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.mark.parametrize("start", ["launcher", "python -m mpr"])
def test_ctrl_c_while_the_cli_imports_exits_130_with_one_line(start: str) -> None:
    done = interrupt_while_importing(start)
    assert "Traceback" not in done.stderr, done.stderr
    assert (done.returncode, done.stderr) == (130, "interrupted\n")


def test_without_the_launcher_the_same_interrupt_shows_a_traceback() -> None:
    """The slow import really is interrupted: unguarded, it ends in a traceback."""
    done = interrupt_while_importing("unguarded")
    assert done.returncode != 130 and "KeyboardInterrupt" in done.stderr


def test_the_launcher_imports_nothing_heavy() -> None:
    code = "import sys, json, mpr.launcher; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = {name.partition(".")[0] for name in json.loads(out.stdout)}
    heavy = {"typer", "click", "rich", "torch", "numpy", "mlflow", "pluggy", "yaml"}
    assert not loaded & heavy
    assert not {m for m in json.loads(out.stdout) if m.startswith("mpr.")} - {
        "mpr.launcher",
        "mpr.signals",
    }


def test_the_console_script_is_the_launcher() -> None:
    (script,) = metadata.entry_points(group="console_scripts", name="mpr")
    assert script.value == "mpr.launcher:main"


def interrupt() -> None:
    raise KeyboardInterrupt


def own_exit() -> None:
    raise typer.Exit(130)  # a 130 of the command's own, not an interrupt


@pytest.mark.parametrize(
    ("body", "stderr"),
    [
        (interrupt, "interrupted\n"),  # Typer alone would exit 130 silently
        (reports_errors(interrupt), "interrupted\n"),  # the command's line, not a second one
        (own_exit, ""),
    ],
    ids=["unreported", "reported", "not an interrupt"],
)
def test_a_command_interrupt_prints_the_line_once(
    body: Callable[[], None],
    stderr: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    app = MprTyper(name="mpr")
    app.command("run")(body)
    app.command("other")(lambda: None)  # a second command, so "run" is a sub-command
    monkeypatch.setattr(sys, "argv", ["mpr", "run"])
    monkeypatch.setattr(mpr.cli, "main", lambda: app(prog_name="mpr"))
    before = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(SystemExit) as stopped:
            launcher.main()
    finally:
        signal.signal(signal.SIGINT, before)
    assert (stopped.value.code, capsys.readouterr().err) == (130, stderr)


def test_an_ignored_sigint_stays_ignored() -> None:
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert launcher._install(launcher._exit_now) is None
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
