"""The tool wrappers: a tool killed by a signal is reported with the signal and the command."""

import subprocess
import sys

import pytest

from toolchain import ToolFailed, check_signal, run_tool, warm_yowasp


def test_a_tool_killed_by_a_signal_is_named():
    command = [sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGBUS)"]
    with pytest.raises(ToolFailed, match=r"python.* -c .* was killed by SIGBUS; stderr: \(empty\)"):
        run_tool(command)


def test_a_build_script_whose_tool_was_killed_is_named(tmp_path):
    script = tmp_path / "build_receiver.sh"
    script.write_text(f"{sys.executable} -c 'import os, signal; os.kill(os.getpid(), signal.SIGSEGV)'\n")
    with pytest.raises(subprocess.CalledProcessError) as info:
        subprocess.check_call(["sh", script.name], cwd=tmp_path)
    with pytest.raises(ToolFailed, match=r"sh build_receiver.sh was killed by SIGSEGV \(exit status 139\)"):
        check_signal(info.value, ["sh", script.name])


def test_an_ordinary_failure_is_left_to_the_caller():
    result = run_tool([sys.executable, "-c", "import sys; sys.exit(3)"])
    assert result.returncode == 3          # not a signal: the caller reports it its own way


def test_warm_tools_compile_nothing_twice():
    # The session fixture (conftest.py) warmed every tool: a second call finds them cached.
    assert warm_yowasp() == []
