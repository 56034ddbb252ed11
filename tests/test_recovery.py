"""The recovery check on the boat's dynamics (safety/recovery.py): its model and its decisions."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from safenav.safety.filter import CBFSafetyFilter
from safenav.safety.presets import aquatic_config
from safenav.safety.recovery import RecoveryCheck, RecoveryConfig, hull_distances, predict
from safenav.tasks import aquatic_drone
from safenav.tasks.aquatic_model import BoatModelParams, discrete_dynamics, simulate
from safenav.tasks.hydrodynamics import HydroParams

HULL = aquatic_drone.HULL_HALF_EXTENTS
CONFIG = RecoveryConfig.for_boat(HydroParams(), BoatModelParams())


def wall(x0: float, y_range=(-4.0, 4.0), step: float = 0.1) -> np.ndarray:
    """Returns along the line ``x = x0``."""
    ys = np.arange(y_range[0], y_range[1] + 1e-9, step)
    return np.column_stack([np.full(len(ys), x0), ys])


def test_the_sway_decays_as_the_planar_model_says():
    # no thrust, no surge, no yaw: only the sway's quadratic drag acts in both models
    step = discrete_dynamics(HydroParams(), dt=0.1, substeps=5, boat=BoatModelParams(), thruster_lag=False)
    reference = simulate(step, [0.0, 0.0, 0.0, 0.0, 0.4, 0.0], np.zeros((CONFIG.steps + 1, 2)))
    fine = replace(CONFIG, substeps=10)
    poses = predict(fine, np.zeros(3), np.array([0.0, 0.4, 0.0]), np.zeros((1, 2)), np.zeros((1, 2)))
    # the model's sway is the y of a boat heading along x
    np.testing.assert_allclose(poses[0, 1:, 1], reference[1:, 1], atol=2e-3)


def test_a_turn_at_speed_slides_the_hull_outward():
    # turning left (omega > 0) at 1 m/s: dw/dt = -u r < 0, the hull slides to starboard, off
    # the circle the unicycle would drive
    poses = predict(CONFIG, np.zeros(3), np.array([1.0, 0.0, 1.0]), np.array([[1.0, 1.0]]), np.array([[1.0, 1.0]]))
    end = poses[0, -1]
    radius = math.hypot(end[0], end[1] - 1.0)  # the unicycle's circle: centre (0, 1), radius 1
    assert radius > 1.02


def test_hull_distance_is_zero_inside_and_the_gap_beside_it():
    pose = np.array([[0.0, 0.0, math.pi / 2]])  # heading +y: the hull's long side along y
    points = np.array([[0.0, 0.0], [HULL[1] + 0.3, 0.0], [0.0, HULL[0] + 0.2]])
    np.testing.assert_allclose(hull_distances(pose, HULL, points)[0], [0.0, 0.3, 0.2], atol=1e-12)


def test_in_open_water_the_action_is_kept():
    check = RecoveryCheck(CONFIG, HULL)
    action = np.array([1.5, -0.3])
    kept, info = check.check((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), np.zeros((0, 2)), action)
    assert kept is action and not info["recovery_replaced"]
    far = wall(20.0)  # beyond the check's range
    kept, info = check.check((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), far, action)
    assert np.array_equal(kept, action) and check.stats.replaced == 0


def test_full_ahead_at_a_near_wall_is_replaced_by_a_way_out():
    check = RecoveryCheck(CONFIG, HULL)
    points = wall(HULL[0] + 1.2)  # the bow 1.2 m from the wall, closing at 1.5 m/s
    safe, info = check.check((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), points, np.array([1.5, 0.0]))
    assert info["recovery_replaced"] and not info["recovery_unrecoverable"]
    assert safe[0] < 1.5  # slowed or backing off
    # the manoeuvre it picked keeps the clearance on its own predicted path
    poses = predict(CONFIG, np.zeros(3), np.array([1.5, 0.0, 0.0]), safe[None], safe[None])
    assert hull_distances(poses, HULL, points).min() >= CONFIG.clearance
    # ... and the same action 0.2 m farther off is kept: after one more step astern still stops in time
    kept, info = check.check((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), wall(HULL[0] + 1.4), np.array([1.5, 0.0]))
    assert not info["recovery_replaced"]


def test_keep_margin_turns_the_boat_back_from_the_edge_of_what_the_check_can_recover():
    # full ahead 1.3 m from a wall: a way out remains after it (kept at the default), but with
    # less than 0.1 m to spare; with keep_margin 0.1 a manoeuvre that keeps that much replaces it
    points, action, velocity = wall(HULL[0] + 1.3), np.array([1.5, 0.0]), (1.5, 0.0, 0.0)
    check = RecoveryCheck(CONFIG, HULL)
    kept, info = check.check((0.0, 0.0, 0.0), velocity, points, action)
    assert not info["recovery_replaced"] and 0.0 <= info["recovery_margin"] < 0.1
    check = RecoveryCheck(replace(CONFIG, keep_margin=0.1), HULL)
    safe, info = check.check((0.0, 0.0, 0.0), velocity, points, action)
    assert info["recovery_replaced"] and not info["recovery_unrecoverable"] and check.stats.replaced == 1
    assert safe[0] < 1.5 and info["recovery_margin"] >= 0.1
    poses = predict(CONFIG, np.zeros(3), np.array(velocity), safe[None], safe[None])
    assert hull_distances(poses, HULL, points).min() >= CONFIG.clearance + 0.1 - 1e-9
    # 1.2 m off no way out remains after the action: replaced as at the default, by the same way out
    plain, plain_info = RecoveryCheck(CONFIG, HULL).check((0.0, 0.0, 0.0), velocity, wall(HULL[0] + 1.2), action)
    wide, wide_info = check.check((0.0, 0.0, 0.0), velocity, wall(HULL[0] + 1.2), action)
    assert np.array_equal(plain, wide) and plain_info == wide_info
    # far from anything the action stands either way
    assert check.check((0.0, 0.0, 0.0), velocity, wall(HULL[0] + 6.0), action)[0] is action


def test_of_the_ways_out_the_one_nearest_the_action_is_taken():
    # a buoy (0.3 m) 2.2 m dead ahead, the action full ahead turning hard to port: several
    # manoeuvres keep the clearance, the one turning to port is nearest
    check = RecoveryCheck(CONFIG, HULL)
    ring = np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)])
    points = 0.3 * ring + [2.2, 0.0]
    action = np.array([1.5, 1.0])
    safe, info = check.check((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), points, action)
    held = check.manoeuvres
    margins, _ = check.margins(np.zeros(3), np.array([1.5, 0.0, 0.0]), points, held, held)
    cost = ((held - action) ** 2).sum(axis=1)
    assert info["recovery_replaced"] and (margins >= 0).sum() > 1
    assert safe[1] > 0 and cost[(held == safe).all(axis=1)][0] == cost[margins >= 0].min()


def test_a_turn_that_would_swing_the_hull_into_a_bank_is_replaced():
    # running north along a bank 0.4 m to starboard at 1.5 m/s: turning hard to port swings
    # the stern and slides the hull outward, onto the bank; straight on is a way out
    check = RecoveryCheck(CONFIG, HULL)
    pose = (0.0, 0.0, math.pi / 2)
    bank = wall(HULL[1] + 0.4, (-6.0, 12.0))
    turn = np.array([1.5, 1.0])
    safe, info = check.check(pose, (1.5, 0.0, 0.0), bank, turn)
    assert info["recovery_replaced"]
    straight, info = check.check(pose, (1.5, 0.0, 0.0), bank, np.array([1.5, 0.0]))
    assert not info["recovery_replaced"]


def test_with_no_way_out_the_path_that_comes_least_close_is_taken_and_counted():
    check = RecoveryCheck(CONFIG, HULL)
    # boxed in at 0.2 m all round, drifting: nothing keeps the clearance
    ring = np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 72, endpoint=False)])
    points = ring * (math.hypot(*HULL) + 0.05)
    safe, info = check.check((0.0, 0.0, 0.0), (0.3, 0.3, 0.0), points, np.array([1.0, 0.0]))
    assert info["recovery_unrecoverable"] and check.stats.unrecoverable == 1
    held = check.manoeuvres
    margins, shortfall = check.margins(np.zeros(3), np.array([0.3, 0.3, 0.0]), points, held, held)
    assert (margins < 0).all()
    pick = int(np.argmin(shortfall))
    assert np.array_equal(safe, held[pick]) and info["recovery_margin"] == pytest.approx(margins[pick])


def test_a_hull_the_model_drives_through_a_line_of_returns_has_not_got_away():
    # 0.6 m off the bow at 1.5 m/s: no way out; full ahead would carry the model's hull through
    # the line and away from it; braking hard (every slower reference brakes alike until the
    # contact) comes least close for least long
    check = RecoveryCheck(CONFIG, HULL)
    safe, info = check.check((0.0, 0.0, 0.0), (1.5, 0.0, 0.0), wall(HULL[0] + 0.6), np.array([1.5, 0.0]))
    assert info["recovery_unrecoverable"] and safe[0] <= 0.5 and safe[1] == 0.0


@pytest.mark.parametrize(
    "field, value",
    [
        ("lag", (0.3, 0.0)),
        ("horizon", 0.05),
        ("clearance", -0.1),
        ("speeds", ()),
        ("substeps", 0),
        ("turns", (0.0, math.nan)),
    ],
)
def test_a_bad_config_is_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        replace(CONFIG, **{field: value})


def test_manoeuvres_outside_the_action_bounds_are_refused_naming_them():
    with pytest.raises(ValueError, match="recovery.speeds"):
        aquatic_config(recovery=replace(CONFIG, speeds=(-1.0, 0.0)))
    with pytest.raises(ValueError, match="recovery.turns"):
        aquatic_config(recovery=replace(CONFIG, turns=(0.0, 2.0)))


def test_the_filter_runs_the_check_and_needs_the_velocity_for_it():
    cfg = aquatic_config(recovery=CONFIG, escape=None)
    filt = CBFSafetyFilter(cfg)
    ranges = np.full(cfg.sectors, 8.0)
    observation = np.concatenate([ranges, np.zeros(cfg.odometry_size), [5.0, 0.0]])
    with pytest.raises(ValueError, match="recovery needs body_velocity"):
        filt.certify(observation, [1.0, 0.0])
    safe, info = filt.certify(observation, [1.0, 0.0], body_velocity=(1.0, 0.0, 0.0))
    assert np.allclose(safe, [1.0, 0.0]) and not info["recovery_replaced"]
    # a return 1.6 m dead ahead of the origin (0.9 m off the bow) closing at 1.5 m/s: the QP's
    # first-order rows let the boat on, the check does not
    ranges[0] = 1.6
    rays = np.full(cfg.sectors * 4, 8.0)
    rays[:2] = rays[-2:] = 1.6
    observation = np.concatenate([ranges, np.zeros(cfg.odometry_size), [5.0, 0.0]])
    safe, info = filt.certify(observation, [1.5, 0.0], ranges_rays=rays, body_velocity=(1.5, 0.0, 0.0))
    assert info["recovery_replaced"] and filt.stats.recovery_steps == 1 and safe[0] < 1.5


def test_returns_it_skips_as_out_of_reach_are_out_of_reach_of_every_path():
    check = RecoveryCheck(CONFIG, HULL)
    rng = np.random.default_rng(4)
    skipped = 0
    for _ in range(300):
        velocity = rng.uniform([-0.5, -0.4, -1.0], [1.6, 0.4, 1.0])
        action = rng.uniform([-0.5, -1.0], [1.5, 1.0])
        points = rng.uniform(-6.0, 6.0, (3, 2))
        if check._out_of_reach(np.zeros(3), velocity, points, action):
            skipped += 1
            held = check.manoeuvres
            first = np.vstack([np.repeat(action[None], len(held), axis=0), held])
            margins, _ = check.margins(np.zeros(3), velocity, points, first, np.vstack([held, held]))
            assert margins.min() >= 0.0
    assert skipped > 20


def test_inside_the_clearance_the_quickest_way_out_replaces_staying_there():
    # a buoy 0.05 m off the stern, backing onto it: the check drives off it
    check = RecoveryCheck(CONFIG, HULL)
    ring = np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)])
    buoy = 0.3 * ring + [-(HULL[0] + 0.35), 0.0]
    safe, info = check.check(np.zeros(3), np.array([-0.3, 0.0, 0.0]), buoy, np.array([-0.5, 0.0]))
    assert info["recovery_replaced"] and info["recovery_unrecoverable"] and safe[0] > 0


def test_inside_the_clearance_an_action_that_comes_no_nearer_is_kept():
    # the same buoy 0.05 m off the stern, the boat already drawing away: the filter's action keeps the say
    check = RecoveryCheck(CONFIG, HULL)
    ring = np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)])
    buoy = 0.3 * ring + [-(HULL[0] + 0.35), 0.0]
    kept, info = check.check(np.zeros(3), np.array([0.5, 0.0, 0.0]), buoy, np.array([1.0, 0.0]))
    assert not info["recovery_replaced"] and info["recovery_margin"] >= 0


def test_with_no_way_out_of_equal_ones_the_one_nearest_the_action_is_taken():
    # parallel to a bank 0.08 m to starboard: every turn swings the hull onto it, straight on at
    # any speed keeps the 0.08 m; of those, the one nearest the action
    check = RecoveryCheck(CONFIG, HULL)
    pose, velocity = np.array([0.0, 0.0, math.pi / 2]), np.array([0.5, 0.0, 0.0])
    bank = wall(HULL[1] + 0.08, (-12.0, 12.0))
    for action in ([0.9, 0.0], [-0.4, 0.0]):
        safe, info = check.check(pose, velocity, bank, np.array(action))
        held = check.manoeuvres
        _, shortfall = check.margins(pose, velocity, bank, held, held)
        best = held[shortfall <= shortfall.min() + 1e-9]
        assert info["recovery_unrecoverable"] and len(best) > 1
        nearest = best[np.argmin(((best - action) ** 2 * check.weights).sum(axis=1))]
        assert np.array_equal(safe, nearest)


@pytest.mark.parametrize(
    "coupled, disturbed, current",
    [(False, False, False), (True, False, False), (False, True, False), (False, False, True)],
)
def test_the_compiled_paths_agree_with_numpy(coupled, disturbed, current):
    """safety/_recovery.c against the numpy reference (compiled=False) on random states and returns."""
    rng = np.random.default_rng(11)
    config = replace(CONFIG, coupled=coupled)
    fast, reference = RecoveryCheck(config, HULL), RecoveryCheck(config, HULL, compiled=False)
    held = fast.manoeuvres
    for _ in range(200):
        if disturbed:  # an estimate set by hand (the observer is off): both read the same
            fast.disturbance = reference.disturbance = rng.uniform(-0.4, 0.4, 2)
        if current:
            fast.current = reference.current = rng.uniform(-0.3, 0.3, 2)
        pose = rng.uniform([-1.0, -1.0, -math.pi], [1.0, 1.0, math.pi])
        velocity = rng.uniform([-0.5, -0.4, -1.0], [1.6, 0.4, 1.0])
        points = rng.uniform(-4.0, 4.0, (int(rng.integers(0, 40)), 2))
        first = np.vstack([np.repeat(rng.uniform([-0.5, -1.0], [1.5, 1.0])[None], len(held), axis=0), held])
        then = np.vstack([held, held])
        for got, want in zip(
            fast.margins(pose, velocity, points, first, then),
            reference.margins(pose, velocity, points, first, then),
            strict=True,
        ):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        action = rng.uniform([-0.5, -1.0], [1.5, 1.0])
        a, info_a = fast.check(pose, velocity, points, action)
        b, info_b = reference.check(pose, velocity, points, action)
        assert np.array_equal(a, b) and info_a["recovery_replaced"] == info_b["recovery_replaced"]
    assert fast.stats == reference.stats and fast.stats.replaced > 10


def test_against_a_bank_the_check_backs_off_rather_than_push_on():
    # the bank 0.1 m inside the bow's line (the lidar sees returns within the hull's length:
    # what a scan above the water sees of a sloping bank the hull is pressed against), the
    # filter's action full ahead: every path starts in contact, the one that gets off ranks first
    check = RecoveryCheck(CONFIG, HULL)
    bank = wall(HULL[0] - 0.1)
    signed = hull_distances(np.zeros((1, 3)), HULL, bank, signed=True)
    assert signed.min() == pytest.approx(-0.1) and hull_distances(np.zeros((1, 3)), HULL, bank).min() == 0.0
    safe, info = check.check(np.zeros(3), np.zeros(3), bank, np.array([1.0, 0.0]))
    assert info["recovery_replaced"] and safe[0] < 0


def test_the_coupled_thrusters_predict_the_simulated_boat_better():
    """The model against the heron in calm water under the NMPC: asked to back off turning hard,
    the boat keeps its way (full differential thrust pushes ahead: reverse thrust is the weaker),
    which the coupled model predicts and independent limits do not."""
    from safenav import tasks
    from safenav.safety.presets import set_low_level

    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": "open_water", "disturbances": "calm"})
    set_low_level(env, "nmpc")
    physics = env.physics
    errors = {True: [], False: []}
    for manoeuvre in ((-0.5, 1.0), (0.0, 1.0), (-0.5, -0.5), (1.0, 1.0), (0.5, -0.5)):
        env.reset()
        for _ in range(40):  # steady at half a metre per second, straight on
            env.step(np.array([0.5, 0.0]))
        body = physics.body_velocity6()
        start = np.array([*physics.position(), physics.heading()])
        path = []
        for _ in range(CONFIG.steps):
            env.step(np.array(manoeuvre))
            path.append(physics.position())
        for coupled in (True, False):
            poses = predict(
                replace(CONFIG, coupled=coupled),
                start,
                np.array([body[0], body[1], body[5]]),
                np.array([manoeuvre]),
                np.array([manoeuvre]),
            )
            errors[coupled].append(float(np.hypot(*(poses[0, -2, :2] - path[-1]))))
    assert errors[True][0] < 0.1 < errors[False][0]  # backing off while turning hard, after 2 s
    assert np.mean(errors[True]) < 0.75 * np.mean(errors[False])


def test_with_coupled_thrusters_a_hard_turn_leaves_less_surge():
    # from rest, full ahead turning hard: the thruster on the inside of the turn cannot give
    # both, so the boat gains less way than with independent limits (and the same going straight)
    both = np.array([[1.0, 1.0]])
    straight = np.array([[1.0, 0.0]])
    for ref, less in ((both, True), (straight, False)):
        coupled = predict(replace(CONFIG, coupled=True), np.zeros(3), np.zeros(3), ref, ref)
        alone = predict(replace(CONFIG, coupled=False), np.zeros(3), np.zeros(3), ref, ref)
        gone_coupled = np.hypot(*coupled[0, 5, :2])
        gone_alone = np.hypot(*alone[0, 5, :2])
        assert (gone_coupled < gone_alone - 0.01) if less else np.isclose(gone_coupled, gone_alone)


def sway_under(
    lateral: float, yaws: np.ndarray, w: float = 0.0, config: RecoveryConfig = CONFIG, substeps: int = 20
) -> np.ndarray:
    """The sway ``(len(yaws),)`` from ``w`` of a boat without surge or yaw rate whose heading steps
    through ``yaws``, pushed by a world-frame acceleration of ``lateral`` along +y (fine integration)."""
    out = []
    for yaw in yaws:
        out.append(w)
        for _ in range(substeps):
            w += config.dt / substeps * (-config.sway_drag * w * abs(w) + math.cos(yaw) * lateral)
    return np.array(out)


def test_the_observer_finds_a_steady_push_on_the_sway():
    # a push of 0.15 m/s^2 along +y while the heading turns slowly from north to east: at the
    # end the push is abeam and the estimate has it; the part along the hull (none) fades
    config = replace(CONFIG, disturbance_window=1.0)
    yaws = np.linspace(math.pi / 2, 0.0, 300)
    check = RecoveryCheck(config, HULL)
    sway = sway_under(0.15, yaws)
    for yaw, w in zip(yaws, sway, strict=True):
        check.observe(yaw, np.array([0.0, w, 0.0]))
    np.testing.assert_allclose(check.disturbance, [0.0, 0.15], atol=0.02)
    # heading along the push, the sway shows nothing of it: the estimate fades over 4 s
    # (memory 2 s), where one that never forgot would keep it
    north = np.full(40, math.pi / 2)
    keeper = RecoveryCheck(replace(config, disturbance_memory=1e9), HULL)
    keeper.disturbance, keeper._previous = check.disturbance.copy(), check._previous
    for yaw, w in zip(north, sway_under(0.15, north, sway[-1]), strict=True):
        check.observe(yaw, np.array([0.0, w, 0.0]))
        keeper.observe(yaw, np.array([0.0, w, 0.0]))
    assert abs(check.disturbance[1]) < 0.15 * math.exp(-2.0) + 0.005 and keeper.disturbance[1] > 0.14
    # off (no window), the estimate stays zero; a reset forgets it
    off = RecoveryCheck(CONFIG, HULL)
    for yaw, w in zip(yaws, sway_under(0.15, yaws), strict=True):
        off.observe(yaw, np.array([0.0, w, 0.0]))
    assert not off.disturbance.any()
    check.reset()
    assert not check.disturbance.any() and check.stats.checks == 0


def test_the_observer_ignores_what_the_model_explains():
    # sway from a turn at speed alone (the centripetal term, no push): the estimate stays near zero
    config = replace(CONFIG, disturbance_window=1.0)
    check = RecoveryCheck(config, HULL)
    w, yaw = 0.0, 0.0
    for _ in range(100):
        check.observe(yaw, np.array([1.0, w, 0.5]))
        for _ in range(20):
            w += config.dt / 20 * (-config.sway_drag * w * abs(w) - 1.0 * 0.5)
            yaw += config.dt / 20 * 0.5
    assert np.hypot(*check.disturbance) < 0.01


def test_a_push_estimated_sets_the_path_on_and_fades():
    # a boat heading +x, pushed toward +y: its path drifts to port; a longer memory drifts further
    still = predict(CONFIG, np.zeros(3), np.array([0.5, 0.0, 0.0]), np.array([[0.5, 0.0]]), np.array([[0.5, 0.0]]))
    y = {}
    for memory in (0.5, 2.0):
        poses = predict(
            replace(CONFIG, disturbance_memory=memory),
            np.zeros(3),
            np.array([0.5, 0.0, 0.0]),
            np.array([[0.5, 0.0]]),
            np.array([[0.5, 0.0]]),
            disturbance=(0.0, 0.2),
        )
        y[memory] = poses[0, -1, 1]
    assert abs(still[0, -1, 1]) < 1e-12 and 0.0 < y[0.5] < y[2.0]


def test_a_boat_set_onto_a_bank_is_turned_off_it_sooner_with_the_observer():
    # heading +y along a bank 0.55 m to starboard (x > 0), a push of 0.15 m/s^2 toward it: full
    # ahead is kept without the estimate (the model's sway decays) and replaced with it
    bank = wall(HULL[1] + 0.55, y_range=(-6.0, 6.0))
    pose, velocity, action = np.array([0.0, 0.0, math.pi / 2]), np.array([1.0, -0.1, 0.0]), np.array([1.0, 0.0])
    blind = RecoveryCheck(CONFIG, HULL)
    kept, info = blind.check(pose, velocity, bank, action)
    assert not info["recovery_replaced"]
    seeing = RecoveryCheck(replace(CONFIG, disturbance_window=1.0), HULL)
    seeing.disturbance = np.array([0.15, 0.0])  # as the observer would have it (tested above)
    seeing._previous = (float(pose[2]), *velocity)
    safe, seen = seeing.check(pose, velocity, bank, action)
    assert seen["recovery_replaced"] and safe[1] > 0  # turned to port, away from the bank
    assert info["recovery_margin"] - seen["recovery_margin"] > 0.05


def test_the_observer_window_must_be_positive():
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="disturbance_window"):
            RecoveryConfig(disturbance_window=bad)
    with pytest.raises(ValueError, match="disturbance_memory"):
        RecoveryConfig(disturbance_memory=0.0)


def test_with_no_way_out_the_margin_rule_takes_the_farthest_nearest_approach():
    # random boats among returns close by: where no manoeuvre keeps the clearance,
    # unrecoverable="margin" takes a path whose least margin is the largest, the default one
    # whose summed shortfall is the least; the two differ on some of them
    rng = np.random.default_rng(5)
    by_margin = RecoveryCheck(replace(CONFIG, unrecoverable="margin"), HULL)
    by_shortfall = RecoveryCheck(CONFIG, HULL)
    held, differ, cases = by_margin.manoeuvres, 0, 0
    for _ in range(300):
        pose = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
        velocity = rng.uniform([-0.3, -0.2, -0.5], [1.0, 0.2, 0.5])
        points = rng.uniform(-1.6, 1.6, (int(rng.integers(3, 30)), 2))
        action = rng.uniform([-0.5, -1.0], [1.5, 1.0])
        a, info = by_margin.check(pose, velocity, points, action)
        b, _ = by_shortfall.check(pose, velocity, points, action)
        if not info["recovery_unrecoverable"]:
            continue
        cases += 1
        margins, shortfall = by_margin.margins(pose, velocity, points, held, held)
        assert margins[(held == a).all(axis=1)].max() == pytest.approx(margins.max())
        assert shortfall[(held == b).all(axis=1)].min() == pytest.approx(shortfall.min())
        differ += not np.array_equal(a, b)
    assert cases > 20 and differ > 0
    with pytest.raises(ValueError, match="unrecoverable"):
        RecoveryConfig(unrecoverable="nearest")


def test_a_current_carries_every_path_and_the_model_runs_through_the_water():
    # a boat at rest over ground in a 0.2 m/s current to the north: it moves through the water
    # at 0.2 m/s to the south, which the sway's drag damps, while the water carries it north
    still = np.zeros((1, 2))
    poses = predict(CONFIG, np.zeros(3), np.zeros(3), still, still, current=(0.0, 0.2))
    without = predict(CONFIG, np.zeros(3), np.zeros(3), still, still)
    assert np.allclose(without[0, :, :2], 0.0)
    end = poses[0, -1]
    assert 0.0 < end[1] < 0.2 * CONFIG.horizon  # on its way north, slower than the water at first
    assert abs(end[0]) < 1e-12
    # moving with the water (0.2 m/s over ground, none through it): carried at the current's speed
    drifting = predict(
        CONFIG, np.array([0.0, 0.0, math.pi / 2]), np.array([0.2, 0.0, 0.0]), still, still, current=(0.0, 0.2)
    )
    steps = drifting.shape[1] - 1
    assert drifting[0, -1, 1] == pytest.approx(0.2 * CONFIG.dt * steps, abs=1e-9)


def test_the_current_observer_finds_the_simulated_lake_s_current():
    """The heron in a uniform 0.12 m/s current (no gusts, no field), steered round a slow circle
    under the NMPC: the observer's estimate points within 15 degrees of the water's velocity and
    closes most of the gap within 30 s (the sway's quadratic drag says little about a small
    slip, so it converges slowly, the part along the hull seen as the heading turns); a boat
    that never turns shows only the part across its hull; off, the estimate stays zero."""
    from safenav import tasks
    from safenav.safety.presets import set_low_level
    from safenav.tasks import hydrodynamics

    truth = np.array([0.085, -0.085])
    estimates = {}
    for turn in (0.3, 0.0):
        env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": "open_water", "disturbances": "calm"})
        set_low_level(env, "nmpc")
        env.reset()
        hydrodynamics.set_current(env.physics.model.ptr, *truth)
        physics = env.physics
        on = RecoveryCheck(replace(CONFIG, current_window=1.0), HULL)
        off = RecoveryCheck(CONFIG, HULL)
        for _ in range(300):
            env.step(np.array([0.6, turn]))
            body = physics.body_velocity6()
            velocity = np.array([body[0], body[1], body[5]])
            for check in (on, off):
                check.check(np.array([*physics.position(), physics.heading()]), velocity, np.zeros((0, 2)), np.zeros(2))
        assert not off.current.any()
        estimates[turn] = on.current.copy()
    circling = estimates[0.3]
    angle = math.acos(float(circling @ truth) / (np.hypot(*circling) * np.hypot(*truth)))
    assert angle < math.radians(15) and np.hypot(*(circling - truth)) < 0.3 * np.hypot(*truth)
    # straight on: the estimate lies across the final heading, short of the current's whole speed
    assert np.hypot(*estimates[0.0]) < np.hypot(*truth)


def test_a_current_estimate_is_bounded_and_its_window_checked():
    check = RecoveryCheck(replace(CONFIG, current_window=0.1, current_max=0.2), HULL)
    for _ in range(50):  # a sway no current explains (a contact's push): held to current_max
        check.check(np.zeros(3), np.array([0.0, 1.0, 0.0]), np.zeros((0, 2)), np.zeros(2))
    assert np.hypot(*check.current) == pytest.approx(0.2)
    for field, value in (("current_window", 0.0), ("current_max", -1.0)):
        with pytest.raises(ValueError, match=field):
            replace(CONFIG, **{field: value})
