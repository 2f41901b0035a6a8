"""commflock export --parquet/--csv: one tidy table per message family, columns named with units."""

import math
import sys

import pandas as pd
import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import Sense, WorldState
from commflock.orchestrator.cli import main
from commflock.orchestrator.export.tables import FAMILIES, export_tables
from common import write_synthetic_log

AGENTS, TICKS = 3, 4


@pytest.fixture
def log_path(tmp_path):
    write_synthetic_log(tmp_path / "log.mcap", agents=AGENTS, ticks=TICKS)
    return tmp_path / "log.mcap"


def test_parquet_gives_a_frame_per_family_with_the_logs_rows(log_path, tmp_path):
    files = export_tables(log_path, tmp_path / "tables", "parquet")
    assert sorted(files) == sorted(FAMILIES) == ["events", "links", "poses", "senses", "statuses"]
    frames = {name: pd.read_parquet(path) for name, path in files.items()}
    for name, frame in frames.items():
        assert list(frame.columns) == [c.name for c in FAMILIES[name]]
    for name in ("poses", "statuses", "senses", "links"):
        assert len(frames[name]) == AGENTS * TICKS
        assert {"k", "t_s", "agent"} <= set(frames[name].columns)
    assert len(frames["events"]) == 2 and list(frames["events"]["kind"]) == ["launch", "end"]

    log = read_log(log_path)
    states = list(log.decoded("commflock/*/world/state", WorldState))
    poses = frames["poses"].set_index(["k", "agent"])
    for st in states:
        for i, (x, y, th) in zip(st.ids, st.poses):
            assert tuple(poses.loc[(st.k, i), ["x_m", "y_m", "theta_rad"]]) == (x, y, th)
            assert poses.loc[(st.k, i), "t_s"] == st.t
    senses = frames["senses"].set_index(["k", "agent"])
    for s in log.decoded("commflock/*/agent/*/sense", Sense):
        row = senses.loc[(s.k, s.id)]
        assert row["neighbours"] == len(s.neighbor_ids) == AGENTS - 1
        assert row["yielding_neighbours"] == (0 if s.id == 0 else 1)  # agent 0 yields, as the others see it
        nearest = min(math.dist(s.pose[:2], p) for p in s.neighbor_positions)
        assert row["nearest_m"] == pytest.approx(nearest)
    links = frames["links"]
    no_link = links[(links["agent"] == 1) & (links["k"] % 2 == 1)]
    assert len(no_link) == TICKS // 2 and no_link["rssi_dbm"].isna().all()
    assert links["rssi_dbm"].notna().sum() == AGENTS * TICKS - TICKS // 2
    statuses = frames["statuses"]
    assert statuses[statuses["agent"] == 1]["waypoint_x_m"].isna().all()
    assert statuses.set_index(["k", "agent"]).loc[(3, 2), "buffer_bytes"] == 302


def test_csv_holds_the_same_tables(log_path, tmp_path):
    parquet = export_tables(log_path, tmp_path / "p", "parquet")
    files = export_tables(log_path, tmp_path / "c", "csv")
    for name, path in files.items():
        a, b = pd.read_parquet(parquet[name]), pd.read_csv(path)
        assert list(a.columns) == list(b.columns) and len(a) == len(b)
        for col in a.columns:
            if a[col].dtype.kind == "f":  # floats written as their shortest repr read back exactly
                assert a[col].fillna(-1e300).tolist() == b[col].fillna(-1e300).tolist(), (name, col)


def test_cli_writes_tables_and_says_what_is_missing(log_path, tmp_path, capsys):
    assert main(["export", str(log_path), "--csv", str(tmp_path / "c"), "--parquet", str(tmp_path / "p")]) == 0
    assert (tmp_path / "c" / "links.csv").is_file() and (tmp_path / "p" / "events.parquet").is_file()
    assert main(["export", str(log_path)]) == 2
    err = capsys.readouterr().err
    assert "--rosbag2 DIR" in err and "Traceback" not in err


def test_parquet_without_pyarrow_is_a_one_line_error(log_path, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if it were not installed
    assert main(["export", str(log_path), "--parquet", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'commflock[tables]'" in err and "--csv" in err and "Traceback" not in err
