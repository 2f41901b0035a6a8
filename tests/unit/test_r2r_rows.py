"""The robot-to-robot rows: their variants, the links drawn from a tick's record, the table."""

import numpy as np

from commflock.bus.messages import R2RFrames
from commflock.orchestrator.experiments import r2r_rows
from commflock.orchestrator.experiments.reproductions.r2r import _busiest_tick
from commflock.orchestrator.views.links import frame_links


def _record(k, lost_to=()):
    return R2RFrames(seq=0, k=k, family=("yield", "yield", "heading", "relay"), sender=(0, 0, 2, 1), receiver=(1, 2, 0, 2),
                     prr=(0.9, 0.2, 1.0, 0.5), arrival=tuple(-1 if r in lost_to else k for r in (1, 2, 0, 2)))


def test_the_variants_are_ideal_then_radio_in_both_fields():
    ideal, lab, corridor = (r2r_rows.variant("fig4.7", d, e) for d, e in r2r_rows.VARIANTS)
    assert ideal.radio.robot_to_robot == "ideal" and ideal.groups[0].params["yielding"] is True
    assert (lab.radio.robot_to_robot, lab.radio.environment) == ("radio", "lab")
    assert (corridor.radio.robot_to_robot, corridor.radio.environment) == ("radio", "corridor")
    assert "yielding" not in r2r_rows.variant("fig4.14", "radio", "lab").groups[0].params


def test_links_join_senders_to_receivers_with_their_prr_and_losses():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    links = frame_links(_record(5, lost_to=(2,)), pos)
    assert len(links) == 4
    np.testing.assert_array_equal(links.a, pos[[0, 0, 2, 1]])
    np.testing.assert_array_equal(links.b, pos[[1, 2, 0, 2]])
    assert links.prr.tolist() == [0.9, 0.2, 1.0, 0.5] and links.lost.tolist() == [False, True, False, True]
    relays = frame_links(_record(5), pos, families=("relay",))
    assert len(relays) == 1 and relays.prr.tolist() == [0.5]
    assert len(frame_links(_record(5), pos, members=(0, 1))) == 1  # only 0 -> 1 stays inside


def test_the_picture_takes_the_tick_with_most_frames_lost():
    records = [_record(1), _record(2, lost_to=(2,)), _record(3, lost_to=(1, 2)), _record(4, lost_to=(0, 1))]
    assert _busiest_tick(records) == 3  # 3 lost (the two frames to 2 and one to 1) beats 2
    assert _busiest_tick([_record(1), _record(2)]) == 1


def test_the_table_has_a_line_per_run_and_counts_frames_per_family():
    row = {"figure": "fig4.7", "delivery": "radio", "environment": "lab", "contacts": {"agent_agent": 0, "agent_obstacle": 0},
           "min_gap_m": 0.05, "iterations": 447, "ticks": 600, "nn_error_m": -0.46, "nn_std_m": 0.06,
           "frames": {"yield": {"sent": 100, "delivered": 97, "lost": 3}, "heading": {"sent": 0, "delivered": 0, "lost": 0}},
           "expected_lost": 2.5}
    ideal = {**row, "delivery": "ideal", "environment": None, "frames": None, "expected_lost": None, "iterations": None}
    lines = r2r_rows.table_lines([row, ideal])
    assert len(lines) == 4
    assert lines[2] == "| fig4.7 (yielding) | radio, lab | 0, 0 | 0.050 | 447 | -0.460 (0.060) | yield 100 / 97 / 3 (2.5) |"
    assert lines[3].endswith("| 600 ticks run | -0.460 (0.060) | — |")


def test_the_builtin_radio_scenarios_are_the_rows_lab_variants():
    import dataclasses

    from commflock.orchestrator.scenarios import resolve_scenario

    for name in r2r_rows.FIGURES:
        builtin = resolve_scenario(f"{name}-radio")
        row = r2r_rows.variant(name, "radio", "lab")
        assert dataclasses.replace(builtin, name=row.name, description=row.description, source=row.source) == row
