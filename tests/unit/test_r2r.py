"""Robot-to-robot delivery as a pure step: receivers, latency, what a receiver holds, reciprocity."""

import numpy as np

from commflock.bus.messages import R2RFrame, WorldState
from commflock.radio import r2r
from commflock.radio.channel import NoFading
from commflock.radio.environments import make_field
from commflock.radio.robot_links import RobotLinks


def config(field=None, r_max=5.0, n=3, dt=0.1):
    links = RobotLinks(field or NoFading(), tx_power_dbm=0.0, pl0_db=40.0, exponent=2.5, noise_floor_dbm=-95.0)
    return r2r.R2RConfig(links=links, seed=1, r_max_m=np.full(n, r_max), dt_s=dt, frame_bytes=50, nominal_bps=19200.0)


def world(k, xs, frames=(), alive=None):
    n = len(xs)
    return WorldState(seq=0, k=k, t=0.1 * k, ids=tuple(range(n)), poses=tuple((x, 0.0, 0.0) for x in xs),
                      velocities=((0.0, 0.0, 0.0),) * n, alive=tuple(alive or (True,) * n), contacts_agent_agent=0,
                      contacts_agent_obstacle=0, min_gap_m=1.0, deadline_misses=0, frames=tuple(frames))


def test_a_notice_reaches_the_neighbours_in_range_at_once_and_is_held_while_it_covers_the_tick():
    cfg = config()
    notice = R2RFrame(family="yield", sender=0, to=-1, value=3.0, stamp=1)
    state, inboxes, record = r2r.deliver(cfg, r2r.initial_state(3), world(2, [0.0, 1.0, 9.0], [notice]))
    assert record.receiver == (1,) and record.arrival == (2,)  # agent 2 is beyond r_max
    assert inboxes[1].yielding == ((0, 3),) and inboxes[2].yielding == ()
    state, inboxes, _ = r2r.deliver(cfg, state, world(3, [0.0, 1.0, 9.0]))
    assert inboxes[1].yielding == ((0, 3),)
    _, inboxes, _ = r2r.deliver(cfg, state, world(4, [0.0, 1.0, 9.0]))
    assert inboxes[1].yielding == ()
    assert record.sent["yield"] == 1 and record.delivered["yield"] == 1 and record.lost["yield"] == 0


def test_a_long_relay_takes_ticks_by_its_airtime():
    cfg = config()
    relay = R2RFrame(family="relay", sender=0, to=1, value=500.0, stamp=0)  # 10 frames of 20.8 ms
    state, inboxes, record = r2r.deliver(cfg, r2r.initial_state(3), world(5, [0.0, 1.0, 2.0], [relay]))
    assert record.arrival == (5, 5, 5, 5, 6, 6, 6, 6, 6, 7)
    assert inboxes[1].relayed == ((0, 200),)
    state, inboxes, _ = r2r.deliver(cfg, state, world(6, [0.0, 1.0, 2.0]))
    assert inboxes[1].relayed == ((0, 250),)


def test_a_far_link_loses_the_frame_and_the_newest_heading_wins():
    cfg = config(r_max=1000.0)
    frames = [R2RFrame(family="heading", sender=0, to=-1, value=1.5, stamp=7),
              R2RFrame(family="heading", sender=1, to=-1, value=0.5, stamp=4)]
    _, inboxes, record = r2r.deliver(cfg, r2r.initial_state(3), world(8, [0.0, 1.0, 900.0], frames))
    assert inboxes[2].heading is None and record.lost["heading"] == 2  # 900 m: no link
    assert inboxes[1].heading == (1.5, 7) and inboxes[1].heading_from == 0
    assert inboxes[0].heading == (0.5, 4)


def test_the_link_is_reciprocal_in_a_faded_field():
    links = config(make_field("corridor", seed=4)).links
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 10, (50, 2)), rng.uniform(0, 10, (50, 2))
    assert np.array_equal(links.power_dbm(a, b), links.power_dbm(b, a))


def test_snr_reports_reach_the_neighbours_and_the_newest_of_each_sender_is_held():
    cfg = config()
    reports = [R2RFrame(family="snr", sender=0, to=-1, value=12.5, stamp=3),
               R2RFrame(family="snr", sender=1, to=-1, value=7.0, stamp=3)]
    state, inboxes, record = r2r.deliver(cfg, r2r.initial_state(3), world(4, [0.0, 1.0, 2.0], reports))
    assert inboxes[2].snr == ((0, 12.5, 3), (1, 7.0, 3)) and inboxes[0].snr == ((1, 7.0, 3),)
    assert record.sent["snr"] == 4 and record.delivered["snr"] == 4
    newer = R2RFrame(family="snr", sender=0, to=-1, value=-1.0, stamp=4)
    _, inboxes, _ = r2r.deliver(cfg, state, world(5, [0.0, 1.0, 2.0], [newer]))
    assert inboxes[2].snr == ((0, -1.0, 4), (1, 7.0, 3))


def test_the_wall_term_charges_each_wall_crossed_reciprocally_and_is_off_by_default():
    wall = ((1.0, -1.0), (2.0, -1.0), (2.0, 1.0), (1.0, 1.0))
    plain = RobotLinks(NoFading(), tx_power_dbm=0.0, pl0_db=40.0, exponent=2.0, noise_floor_dbm=-95.0, walls=(wall,))
    walled = RobotLinks(NoFading(), tx_power_dbm=0.0, pl0_db=40.0, exponent=2.0, noise_floor_dbm=-95.0, walls=(wall,),
                        wall_loss_db=6.0)
    a, b = np.array([[0.0, 0.0], [0.0, 2.0], [1.5, 0.0]]), np.array([[3.0, 0.0], [3.0, 2.0], [3.0, 0.0]])
    assert walled.walls_crossed(a, b).tolist() == [2, 0, 1] == walled.walls_crossed(b, a).tolist()
    np.testing.assert_array_equal(plain.power_dbm(a, b) - walled.power_dbm(a, b), [12.0, 0.0, 6.0])
    assert np.array_equal(walled.power_dbm(a, b), walled.power_dbm(b, a))
