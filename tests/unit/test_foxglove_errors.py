"""commflock export --foxglove: what a user is told when the log cannot be exported."""

import pytest

from commflock.bus.errors import CommflockError
from commflock.bus.log import LogWriter
from commflock.orchestrator.cli import main
from commflock.orchestrator.views.foxglove import export_foxglove


def test_user_errors_say_what_to_do(tmp_path, capsys):
    with pytest.raises(CommflockError, match="ending in .mcap"):
        export_foxglove(tmp_path / "log.mcap", tmp_path / "scene.json")
    assert main(["export", str(tmp_path / "missing.mcap"), "--foxglove", str(tmp_path / "out.mcap")]) == 2
    err = capsys.readouterr().err
    assert "no such log file" in err and "Traceback" not in err
    with LogWriter(tmp_path / "bare.mcap"):
        pass
    with pytest.raises(CommflockError, match="does not carry its scenario"):
        export_foxglove(tmp_path / "bare.mcap", tmp_path / "out.mcap")
