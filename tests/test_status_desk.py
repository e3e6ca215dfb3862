"""The status desk's rationing and snapshot bookkeeping (issue 11: status is read-only and
answered unsigned, a few dozen bytes in and up to 12.8 kB out; ten pollers used to cost the
loop a snapshot each)."""

from __future__ import annotations

from airspring_rt.app.status import StatusDesk

MS = 1_000_000


def test_one_peer_gets_its_rate_and_no_more() -> None:
    desk = StatusDesk()
    peer = ("127.0.0.1", 40000)
    # a burst: the bucket's depth, then refusals
    got = [desk.admit(peer, 0) for _ in range(30)]
    assert got.count(True) == int(StatusDesk.PER_PEER_PER_S)
    assert desk.refused == 30 - int(StatusDesk.PER_PEER_PER_S)
    # polling at 10 a second (airspringctl watch's fastest) is always answered
    desk = StatusDesk()
    assert all(desk.admit(peer, k * 100 * MS) for k in range(200))
    assert desk.refused == 0
    # at 50 a second, about PER_PEER_PER_S of them over a second, after the first burst
    desk = StatusDesk()
    got = [desk.admit(peer, k * 20 * MS) for k in range(500)]  # 10 s
    assert abs(sum(got[250:]) - 5 * StatusDesk.PER_PEER_PER_S) <= 2


def test_many_peers_share_a_total() -> None:
    desk = StatusDesk()
    got = [desk.admit(("127.0.0.1", 40000 + k), 0) for k in range(200)]
    assert got.count(True) == int(StatusDesk.TOTAL_PER_S)
    # a second later the total has refilled
    assert desk.admit(("127.0.0.1", 50000), 1_000 * MS)
    # the peer table stays bounded
    for k in range(1000):
        desk.admit(("127.0.0.1", k), 2_000 * MS + k)
    assert len(desk._buckets) <= StatusDesk.MAX_PEERS


def test_one_snapshot_answers_every_request_asked_before_it() -> None:
    desk = StatusDesk()
    for k in range(10):  # ten pollers within 5 ms
        desk.ask(f"r{k}", k * MS // 2)
    assert desk.needs_snapshot(-1, -1, 5 * MS)  # nothing asked yet: ask once
    assert not desk.needs_snapshot(-1, 5 * MS, 6 * MS)  # on its way: not again
    assert desk.due(-1, 6 * MS) == []  # no snapshot yet, not timed out
    desk.ask("late", 8 * MS)  # asked after the snapshot below was taken
    out = desk.due(7 * MS, 9 * MS)  # the loop's snapshot taken at 7 ms
    assert out == [f"r{k}" for k in range(10)]
    assert [r for r, _ in desk.waiting] == ["late"]
    assert desk.needs_snapshot(7 * MS, 5 * MS, 9 * MS)  # the late one needs a newer one
    assert desk.due(12 * MS, 13 * MS) == ["late"]
    assert not desk.needs_snapshot(12 * MS, 9 * MS, 13 * MS)  # nothing waits


def test_a_lost_snapshot_is_given_up_and_asked_again() -> None:
    desk = StatusDesk()
    desk.ask("r", 0)
    wait = StatusDesk.SNAPSHOT_WAIT_NS
    assert not desk.needs_snapshot(-1, 1, wait // 2)  # on its way
    assert desk.needs_snapshot(-1, 1, wait + 2)  # given up: ask again
    assert desk.due(-1, wait + 1) == ["r"]  # answered with what there is
