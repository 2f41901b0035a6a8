"""Routing (PRR estimates, the -ln PRR metric, tie rule, loops avoided), forwarding and relay placement of the tunnel."""

import math

import numpy as np
import pytest

from commflock.agents.tunnel.forwarding import NodeCounts, NodeQueues, forward_step
from commflock.agents.tunnel.placement import best_sample, gap_ends, relays_needed, safe_step, slots
from commflock.agents.tunnel.routing import RoutingParams, RoutingState, link_cost, prr_estimates, update_routes

P = RoutingParams(destinations=(0,), beacon_period_ticks=1, window_ticks=10, min_prr=0.2, max_metric=30.0, hop_cost=0.1)


def heard_for(state, me, k0, k1, adverts, drop=()):
    """Feed ticks k0..k1 of beacons (sender -> metric), skipping the (tick, sender) pairs in ``drop``."""
    for k in range(k0, k1 + 1):
        state = update_routes(state, k, me, tuple((s, 0, m, -70.0) for s, m in adverts.items()
                                                   if (k, s) not in drop), P)
    return state


def test_the_prr_estimate_counts_the_frames_heard_in_the_window():
    st = heard_for(RoutingState(), 5, 1, 10, {1: 0.0, 2: 0.0}, drop={(k, 2) for k in range(1, 11) if k % 2})
    assert prr_estimates(st, 10, P) == {1: 1.0, 2: 0.5}


def test_the_route_delivers_most_not_fewest_hops():
    assert link_cost(1.0, 0.1) == 0.1 and math.isinf(link_cost(0.0, 0.1))
    # two clean hops deliver more than one of PRR 0.8, and cost less (ETX, 2 against 1.25, would not)
    assert 2 * link_cost(1.0, 0.1) < link_cost(0.8, 0.1)
    # via 1 (PRR 1, advert 0.1: a clean hop beyond it): 0.2; via 2 (PRR 0.8, the destination's
    # neighbour): -ln 0.8 + 0.1 = 0.323
    st = heard_for(RoutingState(), 5, 1, 10, {1: 0.1, 2: 0.0}, drop={(1, 2), (6, 2)})
    assert prr_estimates(st, 10, P)[2] == 0.8
    assert st.routes[0] == (pytest.approx(0.2), 1)


def test_equal_metrics_go_to_the_smaller_id():
    st = heard_for(RoutingState(), 5, 1, 10, {4: 1.0, 3: 1.0})
    assert st.routes[0] == (pytest.approx(1.1), 3)


def test_links_below_min_prr_and_stale_adverts_are_not_used():
    st = heard_for(RoutingState(), 5, 1, 10, {1: 0.0}, drop={(k, 1) for k in range(1, 10)})  # heard once in 10
    assert 0 not in st.routes
    st = heard_for(RoutingState(), 5, 1, 10, {1: 0.0})
    st = heard_for(st, 5, 11, 21, {})  # silence for a window: the advert expires
    assert 0 not in st.routes and st.heard == {}


def test_no_loop_forms_from_a_stale_advert():
    # chain 0 - 1 - 2: node 1 routes to 0 directly, node 2 through 1 (metric 2)
    one = heard_for(RoutingState(), 1, 1, 10, {0: 0.0, 2: 2.0})
    assert one.routes[0] == (0.1, 0)
    # the link 0 - 1 breaks; node 2 still advertises its old metric 2 (through 1)
    for k in range(11, 30):
        one = update_routes(one, k, 1, ((2, 0, 2.0, -70.0),), P)
        # 2's metric is not below 1's feasibility distance (0.1): 1 never routes back through 2;
        # it keeps the fading direct link while the window still holds its frames, then has none
        assert one.routes.get(0, (0.0, 0))[1] == 0
    assert 0 not in one.routes
    # once 1 has had no route for a window, its feasibility distance resets: a real new route is taken
    one = heard_for(one, 1, 30, 45, {3: 1.0})
    assert one.routes[0] == (pytest.approx(1.1), 3)


def test_forwarding_delivers_to_the_sink_queues_without_route_and_drops_at_capacity():
    q, c, out = forward_step(NodeQueues(), NodeCounts(), k=3, me=1, arrived=((0, 1, 50),), generated=(7, 30),
                             routes={}, air_frames=4, frame_bytes=50, capacity=20)
    assert out == () and c.delivered == 50 and c.first_delivery_k == 3
    assert q.bytes_for == {7: 20} and c.dropped_queue == 10 and c.generated == 30
    # the air is shared between destinations in whole frames
    q, c, out = forward_step(NodeQueues({7: 500, 9: 500}), NodeCounts(), k=4, me=1, arrived=(), generated=None,
                             routes={7: (1.0, 2), 9: (3.0, 5)}, air_frames=5, frame_bytes=50, capacity=2000)
    assert out == ((2, 7, 100), (5, 9, 150)) and c.forwarded == 250


def test_the_gap_ends_are_the_live_nodes_nearest_the_other_group():
    a = {0: (2.0, 0.6), 1: (8.0, 0.6), 2: (14.0, 0.6), 3: (20.0, 0.6), 4: (26.0, 0.6)}
    b = {5: (32.0, 0.6), 6: (38.0, 0.6), 7: (44.0, 0.6)}
    assert gap_ends(a, b, set()) == (4, 5)
    assert gap_ends(a, b, {3, 4, 5}) == (2, 6)
    assert gap_ends(a, b, set(b)) is None


def test_slots_split_the_gap_evenly_and_re_planning_never_crosses_a_failed_relay():
    s = slots((14.0, 1.5), (38.0, 1.5), 3)
    assert np.allclose(s[:, 0], [20.0, 26.0, 32.0])
    for dead in range(3):  # the two survivors' new slots stay on their own side of the dead one's body
        new = slots((14.0, 1.5), (38.0, 1.5), 2)[:, 0]
        survivors = [r for r in range(3) if r != dead]
        for r, x in zip(survivors, new):
            assert (x < s[dead, 0]) == (r < dead)


def test_relays_needed_follows_the_planned_hop_snr():
    budget = dict(tx_power_dbm=0.0, pl0_db=40.0, exponent=4.0, noise_floor_dbm=-95.0)
    assert relays_needed(5.0, 15.0, **budget) == 0
    assert relays_needed(24.0, 15.0, **budget) == 2
    assert relays_needed(24.0, 15.0, shadowing_std_db=6.0, **budget) == 3


def test_the_safe_step_keeps_the_shrunk_voronoi_cell():
    p = np.array([0.0, 0.0])
    for q in ([0.5, 0.0], [0.3, 0.3], [1.0, -0.2]):
        step = safe_step(p, (1.0, 0.0), [q], radius_m=0.1, margin_m=0.05)
        n = np.subtract(q, p) / np.hypot(*np.subtract(q, p))
        assert (p + step - (p + np.array(q)) / 2) @ n <= -0.15 + 1e-12
    assert np.allclose(safe_step(p, (1.0, 0.0), [[-1.0, 0.0]], radius_m=0.1, margin_m=0.0), (1.0, 0.0))


def test_the_best_sample_is_the_first_of_the_highest():
    assert best_sample([-90.0, -60.0, -75.0, -60.0]) == 1


def _bend():
    from commflock.agents.tunnel.behavior import planned_snr, tunnel_layout
    from commflock.orchestrator.scenarios import resolve_scenario

    sc = resolve_scenario("tunnel-bend")
    relay = next(g for g in sc.groups if g.behavior == "relay").settings.behavior
    return sc, tunnel_layout(sc), relay, planned_snr(sc, clearance_m=relay.plan_clearance_m,
                                                    margin_db=relay.plan_margin_db)


def test_round_the_bend_one_relay_stands_in_sight_of_both_legs_and_wider_gaps_need_more():
    from commflock.agents.tunnel.placement import path_relays_needed, path_slots
    from commflock.orchestrator.experiments.reproductions.tunnel import GAPS

    sc, layout, relay, snr = _bend()
    needed = []
    for failed in GAPS.values():
        i, j = gap_ends(layout.group_a, layout.group_b, set(failed))
        a, b = np.array(layout.group_a[i]), np.array(layout.group_b[j])
        assert snr(a[None], b[None])[0] < 0.0  # the direct link goes through the rock
        needed.append(path_relays_needed(relay.path, a, b, 15.0, snr_db=snr))
        slot = path_slots(relay.path, a, b, 1, snr_db=snr)
        assert 29.5 <= slot[0, 0] <= 31.5 and slot[0, 1] == 1.5  # at the corner
    assert needed == sorted(needed) and needed[0] < needed[-1]


def test_a_relay_drives_round_the_corner_not_through_the_rock():
    from commflock.agents.tunnel.placement import path_waypoint

    _, _, relay, _ = _bend()
    assert path_waypoint(relay.path, (5.0, 1.5), (31.5, 9.5), tolerance_m=0.03) == (31.5, 1.5)
    assert path_waypoint(relay.path, (31.5, 1.52), (31.5, 9.5), tolerance_m=0.03) == (31.5, 9.5)
    assert path_waypoint(relay.path, (31.5, 9.5), (10.0, 1.5), tolerance_m=0.03) == (31.5, 1.5)
