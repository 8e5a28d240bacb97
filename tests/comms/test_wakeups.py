"""When an agent endpoint wakes its companion's loop: each wake-up costs thread switches at the
control rate, so data that cannot end a wait must not cause one. The in-memory hub calls back on
the publisher's thread, so each publish below has been handled when it returns."""

from __future__ import annotations

import threading

from comms_net import WAIT_S

from mass_fleet.comms import AgentState, ClockTick, Gaussian, InMemoryBus, WorldTruth


def _state(agent_id: int, tick: int) -> AgentState:
    return AgentState(agent_id, tick, tick, 0.01 * tick, (0.0, 0.0), (0.0, 0.0), 1.0, (0.0, 0.0))


def _truth(t_s: float) -> WorldTruth:
    return WorldTruth(t_s=t_s, source_m=(1.0, 2.0), gaussians=(Gaussian(1.0, 2.0, 3.0),), obstacles=())


def test_that_the_lockstep_barrier_is_woken_once_when_the_last_neighbour_arrives() -> None:
    # given agent 1 waiting at the tick-5 barrier for neighbours 2, 3 and 4, notifications counted
    hub = InMemoryBus()
    talkers = {j: hub.agent_endpoint("f", j, {1}) for j in (2, 3, 4)}
    listener = hub.agent_endpoint("f", 1, {2, 3, 4})
    notified: list[int] = []
    notify_all, wait = listener._cond.notify_all, listener._cond.wait
    waiting = threading.Event()

    def counting_notify_all() -> None:
        notified.append(1)
        notify_all()

    def signalling_wait(timeout: float | None = None) -> bool:
        waiting.set()
        return wait(timeout)

    listener._cond.notify_all = counting_notify_all  # type: ignore[method-assign]
    listener._cond.wait = signalling_wait  # type: ignore[method-assign]
    result: list[frozenset[int]] = []
    barrier = threading.Thread(target=lambda: result.append(listener.wait_neighbours_at(5, WAIT_S)))
    barrier.start()
    assert waiting.wait(WAIT_S)
    # when 2 and 3 publish tick 5, then 4
    talkers[2].publish_state(_state(2, 5))
    talkers[3].publish_state(_state(3, 5))
    # then the first two woke nobody, the third woke the barrier once, and nobody is missing
    assert notified == []
    talkers[4].publish_state(_state(4, 5))
    barrier.join(WAIT_S)
    assert not barrier.is_alive()
    assert notified == [1]
    assert result == [frozenset()]
    # and with no barrier waiting, every accepted state notifies as before
    talkers[2].publish_state(_state(2, 6))
    assert notified == [1, 1]
    hub.close()


def test_that_a_truth_ahead_of_the_newest_tick_leaves_the_hook_to_the_tick() -> None:
    # given a lockstep agent whose hook counts calls, at tick 3 (t = 0.03 s)
    hub = InMemoryBus()
    calls: list[str] = []
    agent = hub.agent_endpoint("f", 1, {2}, on_update=lambda: calls.append("hook"))
    world = hub.world_endpoint("f")
    world.publish_tick(ClockTick(tick=3, t_s=0.03, released=True))
    calls.clear()
    # when the world publishes tick 4's truth, then tick 4, then a truth that is late for tick 4
    world.publish_truth(_truth(0.04))
    assert calls == []
    world.publish_tick(ClockTick(tick=4, t_s=0.04, released=True))
    assert calls == ["hook"]
    # and when tick 5 arrives before its own truth, that truth calls the hook (the loop waits for it)
    world.publish_tick(ClockTick(tick=5, t_s=0.05, released=True))
    world.publish_truth(_truth(0.05))
    assert calls == ["hook", "hook", "hook"]
    # then with hook_on_world off, neither truth nor ticks call it, and the data is still kept
    agent.hook_on_world = False
    world.publish_truth(_truth(0.06))
    world.publish_tick(ClockTick(tick=6, t_s=0.06, released=True))
    assert calls == ["hook", "hook", "hook"]
    assert agent.latest_tick() == ClockTick(tick=6, t_s=0.06, released=True)
    assert agent.latest_truth() == _truth(0.06)
    hub.close()
