"""navd.daemon.hub: bounded fan-out, drops counted, sequence order, a slow consumer never blocks."""

from __future__ import annotations

import asyncio
import threading

from navd.daemon.hub import (
    BatchSubscription,
    DirectSubscription,
    Envelope,
    Hub,
    Subscription,
    ThreadSubscription,
)


def test_sequence_numbers_are_global_and_increasing() -> None:
    hub = Hub()
    a = hub.subscribe(Subscription("a", 10))
    b = hub.subscribe(Subscription("b", 10, topics=["/imu"]))
    for i in range(5):
        hub.publish("/imu" if i % 2 == 0 else "/gnss/fix", i, i)
    got_a = a.drain()
    assert [e.seq for e in got_a] == [1, 2, 3, 4, 5]
    assert [e.item for e in b.drain()] == [0, 2, 4]
    assert hub.published == {"/imu": 3, "/gnss/fix": 2}


def test_full_queue_drops_incoming_and_counts_without_affecting_others() -> None:
    hub = Hub()
    slow = hub.subscribe(Subscription("slow", 3))
    fast = hub.subscribe(Subscription("fast", 100))
    for i in range(10):
        hub.publish("/imu", i, 0)
    assert [e.item for e in slow.drain()] == [0, 1, 2]
    assert slow.dropped == 7 and slow.delivered == 3
    assert slow.take_dropped_seqs() == [4, 5, 6, 7, 8, 9, 10]
    assert slow.take_dropped_seqs() == []
    assert len(fast.drain()) == 10 and fast.dropped == 0
    assert hub.stats()["subscribers"]["slow"]["dropped"] == 7


def test_async_get_wakes_consumer() -> None:
    async def main() -> list[int]:
        hub = Hub()
        sub = hub.subscribe(Subscription("s", 10))
        loop = asyncio.get_running_loop()
        for i in range(3):
            loop.call_later(0.01 * (i + 1), hub.publish, "/x", i, 0)
        return [(await asyncio.wait_for(sub.get(), 1.0)).item for _ in range(3)]

    assert asyncio.run(main()) == [0, 1, 2]


def test_stalled_thread_consumer_never_blocks_publisher() -> None:
    hub = Hub()
    sub = hub.subscribe(ThreadSubscription("rec", 50))
    release = threading.Event()
    got: list[int] = []

    def worker() -> None:
        release.wait(5)  # a stalled disk
        while (env := sub.queue.get()) is not None:
            got.append(env.item)

    th = threading.Thread(target=worker)
    th.start()
    for i in range(1000):  # would deadlock if publish blocked
        hub.publish("/imu", i, 0)
    assert sub.dropped == 950 and sub.delivered == 50
    sub.close()
    release.set()
    th.join(5)
    assert got == list(range(50))


def test_batch_subscription_hands_over_in_order_and_ends_after_the_queued_items() -> None:
    hub = Hub()
    sub = hub.subscribe(BatchSubscription("rec", 50, interval_s=0.01))
    got: list[int] = []
    batches: list[int] = []
    started = threading.Event()

    def worker() -> None:
        started.set()
        while (batch := sub.take()) is not None:
            batches.append(len(batch))
            got.extend(env.item for env in batch)

    th = threading.Thread(target=worker)
    th.start()
    started.wait(5)
    for i in range(40):
        hub.publish("/imu", i, 0)
    sub.close()  # everything offered before close() is still handed over
    th.join(5)
    assert not th.is_alive()
    assert got == list(range(40))
    assert sub.delivered == 40 and sub.dropped == 0
    assert sum(batches) == 40 and max(batches) > 1  # in batches, not one wake-up per item


def test_batch_subscription_full_queue_drops_incoming_and_never_blocks() -> None:
    hub = Hub()
    sub = hub.subscribe(BatchSubscription("rec", 50, interval_s=0.01))
    for i in range(1000):  # nobody takes: publish must neither block nor grow the queue past maxsize
        hub.publish("/imu", i, 0)
    assert sub.dropped == 950 and sub.delivered == 50 and len(sub) == 50
    assert sub.stats()["high_water"] == 50
    batch = sub.take(0.0)
    assert batch is not None and [e.item for e in batch] == list(range(50))
    sub.close()
    assert sub.take() is None


def test_direct_subscription_runs_inside_publish_and_counts_a_failing_consumer() -> None:
    hub = Hub()
    seen: list[int] = []

    def consume(env: Envelope) -> None:
        if env.item == 2:
            raise RuntimeError("zenoh went away")
        seen.append(env.item)

    sub = hub.subscribe(DirectSubscription("pub", consume, topics=["/imu"]))
    for i in range(4):
        hub.publish("/imu", i, 0)
        hub.publish("/gnss/fix", i, 0)
    assert seen == [0, 1, 3]  # in publish order, only the wanted topic; the failure did not raise
    assert sub.delivered == 3 and sub.dropped == 1 and "zenoh went away" in sub.errors[0]


def test_routes_follow_subscribe_and_unsubscribe() -> None:
    hub = Hub()
    a = hub.subscribe(Subscription("a", 10, topics=["/imu"]))
    hub.publish("/imu", 1, 0)
    b = hub.subscribe(Subscription("b", 10))  # after /imu was routed once
    hub.publish("/imu", 2, 0)
    hub.unsubscribe(a)
    hub.publish("/imu", 3, 0)
    assert [e.item for e in a.drain()] == [1, 2]
    assert [e.item for e in b.drain()] == [2, 3]
