"""Each decorator alone, over a scripted child, on a scripted blackboard (β blending with its schedule leaves)."""

import itertools

import numpy as np
import py_trees
import pytest

from aprebot.core import keys
from aprebot.core.messages import Target, ThreatTable, TrackSet
from aprebot.decision.threat import beta_schedule
from aprebot.decision.tree.behaviours import BetaSchedule, TTCSchedule
from aprebot.decision.tree.decorators import BetaBlend, TargetHysteresis, YawRateSaturation, YieldToReflex
from aprebot.decision.tree.registry import BuildContext

S = py_trees.common.Status
_ns = itertools.count()


class Scripted(py_trees.behaviour.Behaviour):
    """A child that, on tick k, writes ``writes[k]`` (a {key: value} dict) and returns ``statuses[k]``.

    It also records what it read from ``observe`` keys at each of its ticks.
    """

    def __init__(self, ns, statuses, writes=None, observe=()):
        super().__init__(name="scripted child")
        self.ns, self.statuses, self.writes, self.observe = ns, list(statuses), writes or [], observe
        self.k, self.seen = 0, []

    def update(self):
        store = py_trees.blackboard.Blackboard.storage
        self.seen.append({key: store.get(f"{self.ns}/{key}") for key in self.observe})
        if self.k < len(self.writes):
            for key, value in self.writes[self.k].items():
                store[f"{self.ns}/{key}"] = value
        status = self.statuses[min(self.k, len(self.statuses) - 1)]
        self.k += 1
        return status


def _ctx(cfg):
    return BuildContext(config=cfg, namespace=f"/test_decorators/{next(_ns)}")


def _put(ctx, key, value):
    py_trees.blackboard.Blackboard.storage[f"{ctx.namespace}/{key}"] = value


def _get(ctx, key):
    return py_trees.blackboard.Blackboard.storage[f"{ctx.namespace}/{key}"]


def _target(threat=0.5, ttc=2.0, tid=1):
    return Target(tid, np.array([2.0, 0, 0.3]), np.array([-1.0, 0, 0]), 0.3, "", False,
                  threat, threat, 0.0, ttc, 0.0, 2.0)


# ---------------------------------------------------------------- yaw-rate saturation


def test_yaw_saturation_clips_the_child_request_both_ways(cfg):
    ctx = _ctx(cfg)
    child = Scripted(ctx.namespace, [S.RUNNING] * 4,
                     [{keys.YAW_REQUEST: r} for r in (3.0, -5.0, 0.4, -1.5)])
    node = YawRateSaturation("Yaw limit", {"max_rate_rad_s": 1.5}, ctx, [child])
    out = []
    for _ in range(4):
        node.tick_once()
        out.append(_get(ctx, keys.YAW_RATE))
        assert node.status == S.RUNNING  # the child's status passes through
    assert out == [1.5, -1.5, 0.4, -1.5]


def test_yaw_saturation_outputs_zero_when_the_child_fails(cfg):
    ctx = _ctx(cfg)
    _put(ctx, keys.YAW_REQUEST, 2.0)  # stale request left from before
    node = YawRateSaturation("Yaw limit", {"max_rate_rad_s": 1.0}, ctx, [Scripted(ctx.namespace, [S.FAILURE])])
    node.tick_once()
    assert _get(ctx, keys.YAW_RATE) == 0.0 and node.status == S.FAILURE


# ---------------------------------------------------------------- yielding to the reflex


def _yield(cfg, target, skill_active=False, request=2.0, status=S.RUNNING):
    """One tick of YieldToReflex (horizon 0.8 s) over a child requesting ``request`` rad/s."""
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, target)
    _put(ctx, keys.SKILL_ACTIVE, skill_active)
    child = Scripted(ctx.namespace, [status], [{keys.YAW_REQUEST: request}])
    node = YieldToReflex("Yield to reflex", {"horizon_s": 0.8}, ctx, [child])
    node.tick_once()
    assert node.status == status  # the child's status passes through
    return _get(ctx, keys.YAW_REQUEST), node.feedback_message


def test_yield_to_reflex_zeroes_the_turn_while_a_skill_owns_the_legs(cfg):
    rate, why = _yield(cfg, _target(ttc=3.0), skill_active=True)
    assert rate == 0.0 and "skill" in why and "yields" in why


def test_yield_to_reflex_zeroes_the_turn_under_the_horizon(cfg):
    rate, why = _yield(cfg, _target(ttc=0.5), request=-1.7)
    assert rate == 0.0 and "TTC 0.50 s < 0.80 s" in why


@pytest.mark.parametrize("ttc", [0.8, 3.0])
def test_yield_to_reflex_passes_the_turn_otherwise(cfg, ttc):
    rate, why = _yield(cfg, _target(ttc=ttc), request=-1.7)
    assert rate == -1.7 and "passes" in why
    assert _yield(cfg, None, request=0.6)[0] == 0.6  # no target: nothing to yield to


def test_yield_to_reflex_does_not_count_the_yielded_leaf_as_engaged(cfg):
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, _target(ttc=0.3))
    _put(ctx, keys.SKILL_ACTIVE, False)
    child = Scripted(ctx.namespace, [S.RUNNING], [{keys.YAW_REQUEST: 2.0}])
    child.LABEL, child.engaged = "reorient", True
    node = YieldToReflex("Yield to reflex", {"horizon_s": 0.8}, ctx, [child])
    node.tick_once()
    assert not child.engaged


# ---------------------------------------------------------------- beta schedules and blending


def _schedule_params(cfg):
    return {"schedule": "smoothstep", "threat_low": cfg.beta.threat_low, "threat_high": cfg.beta.threat_high}


def _evade(ctx, cfg, child, schedule=None):
    """BetaBlend over Sequence [schedule leaf, ``child``]: the schedule writes β before the child reads it."""
    schedule = schedule or BetaSchedule("Beta", _schedule_params(cfg), ctx)
    seq = py_trees.composites.Sequence("Evade", memory=False, children=[schedule, child])
    return BetaBlend("Beta blend", {}, ctx, [seq])


@pytest.mark.parametrize("threat", [0.0, 0.6, 0.85, 1.1, 3.0])
def test_beta_schedule_writes_g_of_the_targets_threat(cfg, threat):
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, _target(threat))
    node = BetaSchedule("Beta", _schedule_params(cfg), ctx)
    node.tick_once()
    assert node.status == S.SUCCESS
    assert _get(ctx, keys.BETA) == pytest.approx(beta_schedule(threat, cfg.beta.threat_low, cfg.beta.threat_high))
    _put(ctx, keys.TARGET, None)
    node.tick_once()
    assert node.status == S.SUCCESS and _get(ctx, keys.BETA) == 0.0


@pytest.mark.parametrize("threat", [0.0, 0.6, 0.85, 1.1, 3.0])
def test_beta_blend_weighs_by_the_beta_the_schedule_wrote_before_the_child(cfg, threat):
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, _target(threat))
    nav, reflex = np.array([-0.4, 0.0]), np.array([0.0, 1.0])
    child = Scripted(ctx.namespace, [S.SUCCESS], [{keys.NAV_CMD: nav, keys.REFLEX_CMD: reflex}],
                     observe=(keys.BETA,))
    node = _evade(ctx, cfg, child)
    node.tick_once()
    beta = beta_schedule(threat, cfg.beta.threat_low, cfg.beta.threat_high)
    assert child.seen[0][keys.BETA] == pytest.approx(beta)  # the child saw this tick's beta
    assert _get(ctx, keys.BETA) == pytest.approx(beta)
    np.testing.assert_allclose(_get(ctx, keys.V_CMD), (1 - beta) * nav + beta * reflex)


def test_beta_blend_without_target_is_idle_success_with_a_zero_command(cfg):
    """Nothing to evade is the normal case: the leaves below fail without a target, the blend
    commands nothing and succeeds (so the root succeeds on an empty scene)."""
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, None)
    child = Scripted(ctx.namespace, [S.FAILURE], [{keys.NAV_CMD: np.ones(2), keys.REFLEX_CMD: np.ones(2)}])
    node = _evade(ctx, cfg, child)
    node.tick_once()
    assert child.k == 1  # the child still ticked (its leaves reset their engagement)
    assert _get(ctx, keys.BETA) == 0.0
    np.testing.assert_array_equal(_get(ctx, keys.V_CMD), [0.0, 0.0])
    assert node.status == S.SUCCESS


def test_beta_blend_with_a_target_and_a_failing_child_commands_nothing_and_fails(cfg):
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, _target(1.0))
    child = Scripted(ctx.namespace, [S.FAILURE], [{keys.NAV_CMD: np.ones(2), keys.REFLEX_CMD: np.ones(2)}])
    node = _evade(ctx, cfg, child)
    node.tick_once()
    assert _get(ctx, keys.BETA) == 1.0
    np.testing.assert_array_equal(_get(ctx, keys.V_CMD), [0.0, 0.0])
    assert node.status == S.FAILURE


@pytest.mark.parametrize("threat", [0.3, 0.45, 0.55])
def test_beta_blend_weighs_the_reflex_policys_own_command_by_beta_once(cfg, threat):
    """a = (1 − β)·a_nav + β·a_reflex with a_reflex the policy's full command: the reflex's share
    of the command is β, not β² (the analytic policy does not pre-multiply by β)."""
    from aprebot.core.messages import RobotState
    from aprebot.decision.reflex import AnalyticSidestepReflex, ReflexObservation

    beta = beta_schedule(threat, cfg.beta.threat_low, cfg.beta.threat_high)
    assert 0.0 < beta < 1.0
    target = _target(threat)
    policy = AnalyticSidestepReflex(max_speed_m_s=1.0, away_fraction=0.3)
    action = policy.act(ReflexObservation(0.0, RobotState.at_rest(), target, beta))
    assert action.intensity == 1.0
    assert np.linalg.norm(action.v_body) == pytest.approx(1.0)  # its own speed, whatever β is
    ctx = _ctx(cfg)
    _put(ctx, keys.TARGET, target)
    nav = np.array([-0.5, 0.0])
    child = Scripted(ctx.namespace, [S.SUCCESS], [{keys.NAV_CMD: nav, keys.REFLEX_CMD: action.v_body}])
    node = _evade(ctx, cfg, child)
    node.tick_once()
    v = _get(ctx, keys.V_CMD)
    np.testing.assert_allclose(v, (1 - beta) * nav + beta * action.v_body)
    # the reflex's lateral share is β·|v_reflex,y| (β² would be visibly smaller at these β)
    assert abs(v[1]) == pytest.approx(beta * abs(action.v_body[1]))
    assert abs(v[1]) > beta * beta * abs(action.v_body[1]) + 1e-3


def test_beta_schedule_refuses_inverted_thresholds(cfg):
    from aprebot.decision.tree.loader import NodeParamError

    with pytest.raises(NodeParamError, match="must exceed"):
        BetaSchedule("b", {"schedule": "linear", "threat_low": 1.0, "threat_high": 0.5}, _ctx(cfg))


def test_ttc_schedule_switches_fully_to_the_reflex_under_the_ttc_threshold(cfg):
    ctx = _ctx(cfg)
    nav, reflex = np.array([-0.5, 0.0]), np.array([0.0, 1.0])
    child = Scripted(ctx.namespace, [S.SUCCESS] * 2, [{keys.NAV_CMD: nav, keys.REFLEX_CMD: reflex}] * 2)
    node = _evade(ctx, cfg, child, TTCSchedule("TTC switch", {"reflex_ttc_s": 1.0}, ctx))
    _put(ctx, keys.TARGET, _target(ttc=2.5))
    node.tick_once()
    assert _get(ctx, keys.BETA) == 0.0
    np.testing.assert_allclose(_get(ctx, keys.V_CMD), nav)
    _put(ctx, keys.TARGET, _target(ttc=0.8))
    node.tick_once()
    assert _get(ctx, keys.BETA) == 1.0
    np.testing.assert_allclose(_get(ctx, keys.V_CMD), reflex)


# ---------------------------------------------------------------- target-switching hysteresis


def _table(threats: dict[int, float]) -> ThreatTable:
    ids = np.array(list(threats), dtype=np.int64)
    t = np.array(list(threats.values()), dtype=float)
    e = np.zeros(0)
    lidar = TrackSet.from_arrays(ids, np.zeros((len(ids), 3)), np.zeros((len(ids), 3)), np.full(len(ids), 0.3))
    return ThreatTable(lidar, t, 1.0 / np.maximum(t, 1e-6), TrackSet.empty(), e, e)


def _hysteresis(cfg, n=3, margin=0.1, release=0.03):
    ctx = _ctx(cfg)
    node = TargetHysteresis(
        "Target switching", {"switch_ticks": n, "switch_margin": margin, "release_threat": release,
                             "rank_by": "threat"}, ctx, [Scripted(ctx.namespace, [S.SUCCESS])],
    )

    def tick(threats: dict[int, float]):
        table = _table(threats)
        _put(ctx, keys.THREATS, table)
        candidate = int(table.lidar_ids[np.argmax(table.lidar_threat)]) if threats else None
        _put(ctx, keys.TARGET_CANDIDATE, candidate)
        node.decorated.statuses = [S.SUCCESS if candidate is not None else S.FAILURE]
        node.tick_once()
        return _get(ctx, keys.TARGET_ID)

    return tick


def test_hysteresis_ignores_a_one_tick_spike_of_another_track(cfg):
    tick = _hysteresis(cfg, n=3)
    assert tick({1: 0.5, 2: 0.2}) == 1
    assert tick({1: 0.5, 2: 0.9}) == 1  # spike
    assert [tick({1: 0.5, 2: 0.2}) for _ in range(5)] == [1] * 5


def test_hysteresis_switches_after_exactly_n_ticks_of_higher_threat(cfg):
    tick = _hysteresis(cfg, n=3)
    tick({1: 0.5, 2: 0.2})
    assert [tick({1: 0.5, 2: 0.9}) for _ in range(4)] == [1, 1, 2, 2]


def test_hysteresis_needs_consecutive_ticks(cfg):
    tick = _hysteresis(cfg, n=3)
    tick({1: 0.5, 2: 0.2})
    seq = [{1: 0.5, 2: 0.9}, {1: 0.5, 2: 0.9}, {1: 0.5, 2: 0.3}, {1: 0.5, 2: 0.9}, {1: 0.5, 2: 0.9}]
    assert [tick(s) for s in seq] == [1, 1, 1, 1, 1]
    assert tick({1: 0.5, 2: 0.9}) == 2


def test_hysteresis_lead_within_the_margin_does_not_count(cfg):
    tick = _hysteresis(cfg, n=2, margin=0.1)
    tick({1: 0.5, 2: 0.2})
    assert [tick({1: 0.5, 2: 0.54}) for _ in range(5)] == [1] * 5  # 8 % higher < 10 % margin
    assert [tick({1: 0.5, 2: 0.6}) for _ in range(2)] == [1, 2]


def test_hysteresis_switches_at_once_when_the_target_dies(cfg):
    tick = _hysteresis(cfg, n=5)
    tick({1: 0.5, 2: 0.2})
    assert tick({2: 0.2}) == 2


def test_hysteresis_drops_the_target_when_every_track_is_gone(cfg):
    tick = _hysteresis(cfg, n=3)
    assert tick({1: 0.5}) == 1
    assert tick({}) is None
    assert tick({4: 0.3}) == 4  # a new track is engaged at once


def test_hysteresis_release_without_candidate(cfg):
    ctx = _ctx(cfg)
    node = TargetHysteresis("h", {"switch_ticks": 3, "switch_margin": 0.1, "release_threat": 0.03,
                                  "rank_by": "threat"}, ctx, [Scripted(ctx.namespace, [S.SUCCESS, S.FAILURE, S.FAILURE])])
    _put(ctx, keys.THREATS, _table({1: 0.5}))
    _put(ctx, keys.TARGET_CANDIDATE, 1)
    node.tick_once()
    assert _get(ctx, keys.TARGET_ID) == 1
    _put(ctx, keys.THREATS, _table({1: 0.04}))  # below engage, above release: kept
    _put(ctx, keys.TARGET_CANDIDATE, None)
    node.tick_once()
    assert _get(ctx, keys.TARGET_ID) == 1
    _put(ctx, keys.THREATS, _table({1: 0.01}))  # below release: let go
    node.tick_once()
    assert _get(ctx, keys.TARGET_ID) is None
