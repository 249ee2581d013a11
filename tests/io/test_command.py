"""granpde.io.command: the command line the written files record."""

from __future__ import annotations

from granpde.io.command import recording_command, running_command

# --- moved from test_storage.py ---


def test_recording_command_nests_and_quotes():
    with recording_command(["run", "my scene.toml"]):
        assert running_command() == "run 'my scene.toml'"
        with recording_command(["steady"]):
            assert running_command() == "steady"
        assert running_command() == "run 'my scene.toml'"
    assert running_command() is None
