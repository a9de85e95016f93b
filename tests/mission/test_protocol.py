"""mission.protocol: GCS and vehicle state machines against each other through a fake lossy link.

The link carries real MAVLink 2 frames (packed and parsed by pymavlink, so float32 rounding and
addressing are the wire's), drops, duplicates and reorders them with a seeded generator, and
runs on a simulated clock: no sockets, no sleeps. The property under test: the vehicle always
ends with either its old mission or the whole new one, and the GCS reports either success with
exactly that mission or a clear error.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission import protocol as p
from mission.errors import LocalProtocolError, ProtocolError, RemoteProtocolError, TransferTimeout
from mission.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_MISSION,
    MissionItem,
    deg_to_e7,
    first_difference,
)

HOME_LAT, HOME_LON = -35.363261, 149.165230  # ArduPilot SITL default home (docs/design.md, Conventions)


def make_mission(n: int, *, offset_m: float = 0.0) -> list[MissionItem]:
    """A hand-made mission of n items: home, take-off, waypoints with speed changes, land."""
    items = [MissionItem(seq=0, command=MAV_CMD_NAV_WAYPOINT, frame=MAV_FRAME_GLOBAL, x=deg_to_e7(HOME_LAT), y=deg_to_e7(HOME_LON), z=584.0)]
    for seq in range(1, n):
        if seq == 1:
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_TAKEOFF, z=100.0))
        elif seq == n - 1:
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_LAND, x=deg_to_e7(HOME_LAT), y=deg_to_e7(HOME_LON + 0.001)))
        elif seq % 7 == 0:
            items.append(MissionItem(seq=seq, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, param1=1.0, param2=7.3 + seq / 10))
        else:
            lat = HOME_LAT + (seq * 1.37 + offset_m) * 1e-5
            lon = HOME_LON + math.sin(seq / 5) * 1e-3
            items.append(MissionItem(seq=seq, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(lat), y=deg_to_e7(lon), z=100.0 + seq * 0.1))
    return items[:n]


def wire(items: list[MissionItem]) -> list[MissionItem]:
    return [p.to_wire(i) for i in items]


# ------------------------------------------------------------------------------------------
# The fake link


@dataclass
class Endpoint:
    """One side of the link: a machine, its MAVLink ids, a packer and a parser of its own."""

    machine: Any
    system: int
    component: int
    sent: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.packer = mavlink.MAVLink(None, srcSystem=self.system, srcComponent=self.component)
        self.parser = mavlink.MAVLink(None)


class FakeLink:
    """A broadcast medium between endpoints: every frame reaches every other endpoint after
    `latency_s` (plus an extra delay when reordered), unless dropped; duplicates are delivered
    twice. Seeded, so every failure is reproducible."""

    def __init__(self, *, seed: int = 0, loss: float = 0.0, duplicate: float = 0.0, reorder: float = 0.0, latency_s: float = 0.002) -> None:
        self.rng = np.random.default_rng(seed)
        self.loss, self.duplicate, self.reorder, self.latency_s = loss, duplicate, reorder, latency_s
        self.endpoints: list[Endpoint] = []
        self.queue: list[tuple[float, int, Endpoint, bytes]] = []
        self.order = itertools.count()
        self.delivered: list[tuple[float, str]] = []

    def add(self, endpoint: Endpoint) -> Endpoint:
        self.endpoints.append(endpoint)
        return endpoint

    def send(self, source: Endpoint, messages: list[Any], now_s: float) -> None:
        for msg in messages:
            frame = bytes(msg.pack(source.packer))
            source.packer.seq = (source.packer.seq + 1) % 256
            source.sent.append(msg)
            for dest in self.endpoints:
                if dest is source:
                    continue
                copies = 2 if self.rng.random() < self.duplicate else 1
                for _ in range(copies):
                    if self.rng.random() < self.loss:
                        continue
                    delay = self.latency_s
                    if self.rng.random() < self.reorder:
                        delay += self.rng.uniform(1.0, 5.0) * self.latency_s
                    heapq.heappush(self.queue, (now_s + delay, next(self.order), dest, frame))

    def next_time(self) -> float | None:
        return self.queue[0][0] if self.queue else None

    def deliver_due(self, now_s: float) -> None:
        while self.queue and self.queue[0][0] <= now_s:
            _, _, dest, frame = heapq.heappop(self.queue)
            for msg in dest.parser.parse_buffer(frame) or []:
                self.delivered.append((now_s, msg.get_type()))
                self.send(dest, dest.machine.receive(msg, now_s), now_s)


def run(link: FakeLink, clients: list[Endpoint], *, until_s: float = 3600.0, start_s: float = 0.0) -> float:
    """Advance the simulated clock event by event until every client is done; returns the time."""
    now = start_s
    while now < until_s:
        for ep in link.endpoints:
            link.send(ep, ep.machine.poll(now), now)
        if all(c.machine.done for c in clients):
            return now
        candidates = [t for t in [link.next_time(), *(ep.machine.next_deadline_s for ep in link.endpoints)] if t is not None]
        if not candidates:
            return now
        now = max(now, min(candidates))
        link.deliver_due(now)
    raise AssertionError("simulation did not finish")


def drain(link: FakeLink, *, start_s: float = 0.0, until_s: float = 3600.0) -> float:
    """Run until nothing is in flight and no machine has a timer left (the vehicle's own
    timeouts have run out too)."""
    now = start_s
    while now < until_s:
        for ep in link.endpoints:
            link.send(ep, ep.machine.poll(now), now)
        candidates = [t for t in [link.next_time(), *(ep.machine.next_deadline_s for ep in link.endpoints)] if t is not None]
        if not candidates:
            return now
        now = max(now, min(candidates))
        link.deliver_due(now)
    raise AssertionError("simulation did not settle")


def pair(*, config: p.TransferConfig = p.TransferConfig(), server_kwargs: dict[str, Any] | None = None, **link_kwargs: Any):
    link = FakeLink(**link_kwargs)
    server = link.add(Endpoint(p.MissionServer(system=1, component=1, config=config, **(server_kwargs or {})), 1, 1))
    client = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, config=config), 255, 190))
    return link, client, server


def upload(link: FakeLink, client: Endpoint, items: list[MissionItem], *, now_s: float = 0.0, **kwargs: Any) -> float:
    link.send(client, client.machine.upload(items, now_s, **kwargs), now_s)
    return run(link, [client], start_s=now_s)


def download(link: FakeLink, client: Endpoint, *, now_s: float = 0.0, **kwargs: Any) -> float:
    link.send(client, client.machine.download(now_s, **kwargs), now_s)
    return run(link, [client], start_s=now_s)


# ------------------------------------------------------------------------------------------
# Happy paths


def test_upload_then_readback_returns_the_mission_exactly_as_the_wire_carries_it() -> None:
    link, client, server = pair()
    items = make_mission(40)
    t_up = upload(link, client, items)
    result = client.machine.result()
    assert result.operation == "upload" and len(result.items) == 40 and result.retries == 0
    assert list(server.machine.mission()) == wire(items)
    t_down = download(link, client, now_s=t_up)
    back = client.machine.result()
    assert back.operation == "download"
    assert first_difference(wire(items), list(back.items)) is None
    # float32: 7.3 + 14/10 does not survive the wire bit for bit, so to_wire matters
    assert back.items[14].param2 != items[14].param2 and back.items[14].param2 == pytest.approx(items[14].param2, rel=1e-7)
    assert t_down > t_up
    assert back.items[0].current == 1 and all(i.current == 0 for i in back.items[1:])


def test_empty_upload_clears_and_clear_all_clears() -> None:
    link, client, server = pair()
    upload(link, client, make_mission(5))
    assert len(server.machine.mission()) == 5
    upload(link, client, [])
    assert client.machine.result().items == () and server.machine.mission() == ()
    upload(link, client, make_mission(5))
    link.send(client, client.machine.clear(10.0), 10.0)
    run(link, [client], start_s=10.0)
    assert client.machine.result().operation == "clear" and server.machine.mission() == ()
    download(link, client, now_s=20.0)
    assert client.machine.result().items == ()


def test_mission_types_are_stored_separately() -> None:
    link, client, server = pair()
    fence = [MissionItem(seq=i, command=mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, param1=3, x=deg_to_e7(HOME_LAT + i * 1e-4), y=deg_to_e7(HOME_LON)) for i in range(3)]
    upload(link, client, make_mission(6))
    upload(link, client, fence, mission_type=p.MISSION_TYPE_FENCE)
    assert len(server.machine.mission()) == 6 and len(server.machine.mission(p.MISSION_TYPE_FENCE)) == 3
    assert all(i.mission_type == p.MISSION_TYPE_FENCE for i in server.machine.mission(p.MISSION_TYPE_FENCE))
    download(link, client, mission_type=p.MISSION_TYPE_FENCE)
    assert len(client.machine.result().items) == 3
    link.send(client, client.machine.clear(0.0, mission_type=p.MISSION_TYPE_ALL), 0.0)
    run(link, [client])
    assert server.machine.mission() == () and server.machine.mission(p.MISSION_TYPE_FENCE) == ()


def test_legacy_mission_request_is_answered_with_mission_item_int() -> None:
    # ArduPilot asks for items with the deprecated MISSION_REQUEST (tests/data/ardupilot-sitl/README.md)
    link, client, server = pair(server_kwargs={"legacy_requests": True})
    upload(link, client, make_mission(8))
    assert {m.get_type() for m in server.sent} == {"MISSION_REQUEST", "MISSION_ACK"}
    assert {m.get_type() for m in client.sent} == {"MISSION_COUNT", "MISSION_ITEM_INT"}
    assert len(server.machine.mission()) == 8
    # and a vehicle answers a legacy request with MISSION_ITEM_INT too
    msg = mavlink.MAVLink_mission_request_message(1, 1, 3, 0)
    msg.pack(mavlink.MAVLink(None, srcSystem=42, srcComponent=7))
    [answer] = server.machine.receive(msg, 0.0)
    assert answer.get_type() == "MISSION_ITEM_INT" and answer.seq == 3


def test_every_answer_goes_to_the_sender_system_and_component() -> None:
    link = FakeLink()
    server = link.add(Endpoint(p.MissionServer(system=1, component=1), 1, 1))
    gcs_a = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, own_system=255, own_component=190), 255, 190))
    gcs_b = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, own_system=250, own_component=0), 250, 0))
    upload(link, gcs_a, make_mission(5))
    download(link, gcs_b)
    assert len(gcs_b.machine.result().items) == 5
    targets = {(m.get_type(), m.target_system, m.target_component) for m in server.sent}
    assert targets >= {("MISSION_REQUEST_INT", 255, 190), ("MISSION_ACK", 255, 190), ("MISSION_COUNT", 250, 0), ("MISSION_ITEM_INT", 250, 0)}
    assert all((t, c) in ((255, 190), (250, 0)) for _, t, c in targets)


def test_messages_for_other_systems_are_ignored() -> None:
    server = p.MissionServer(system=1, component=1)
    msg = mavlink.MAVLink_mission_count_message(2, 1, 5, 0)  # for system 2
    msg.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
    assert server.receive(msg, 0.0) == [] and server.state is p.ServerState.IDLE
    heartbeat = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    heartbeat.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
    assert server.receive(heartbeat, 0.0) == []


# ------------------------------------------------------------------------------------------
# Lossy links: whole mission or a clear error, never a silent partial one


@pytest.mark.parametrize("loss", [0.0, 0.05, 0.1, 0.2, 0.3])
@pytest.mark.parametrize("seed", range(6))
def test_lossy_link_delivers_the_whole_mission(loss: float, seed: int) -> None:
    link, client, server = pair(seed=seed, loss=loss, duplicate=loss / 2, reorder=loss)
    old = make_mission(12, offset_m=500.0)
    server.machine.set_mission(wire(old))
    items = make_mission(60)
    t = upload(link, client, items)
    # with adaptive re-sends, 30% loss each way still gets through well inside the give-up budget
    assert client.machine.state is p.ClientState.DONE, client.machine.error
    assert list(server.machine.mission()) == wire(items)
    download(link, client, now_s=t)
    assert client.machine.state is p.ClientState.DONE, client.machine.error
    assert first_difference(wire(items), list(client.machine.result().items)) is None


@pytest.mark.parametrize("seed", range(12))
def test_spec_schedule_under_heavy_loss_is_whole_or_a_clear_error(seed: int) -> None:
    # The spec's fixed schedule gives up after 5 retries: at 45% loss each way some uploads
    # fail. Whatever happens, the vehicle holds the old or the whole new mission.
    link, client, server = pair(config=p.SPEC_CONFIG, seed=seed, loss=0.45, duplicate=0.1, reorder=0.2)
    old = wire(make_mission(12, offset_m=500.0))
    server.machine.set_mission(old)
    items = make_mission(30)
    upload(link, client, items)
    drain(link)  # let the vehicle's own timers run out
    stored = list(server.machine.mission())
    assert stored in (old, wire(items))
    if client.machine.state is p.ClientState.DONE:
        assert stored == wire(items)
    else:
        assert isinstance(client.machine.error, ProtocolError) and str(client.machine.error)


def test_dead_link_times_out_after_the_spec_budget_naming_the_step() -> None:
    link, client, server = pair(config=p.SPEC_CONFIG, loss=1.0)
    t = upload(link, client, make_mission(5))
    err = client.machine.error
    assert isinstance(err, TransferTimeout)
    assert "MISSION_REQUEST for item 0 after MISSION_COUNT" in str(err) and "9.0 s" in str(err)
    assert t == pytest.approx(9.0)
    counts = [m for m in client.sent if m.get_type() == "MISSION_COUNT"]
    assert len(counts) == 6  # the first send and 5 retries, 1500 ms apart
    with pytest.raises(TransferTimeout):
        client.machine.result()


def test_adaptive_timer_resends_early_but_gives_up_no_sooner() -> None:
    link, client, server = pair(latency_s=0.001)
    t = upload(link, client, make_mission(10))
    rtt = client.machine.rtt.srtt_s
    assert rtt is not None and rtt < 0.01
    link.loss = 1.0  # the link dies; the download's first step has a measured RTT to go by
    t_end = download(link, client, now_s=t)
    assert isinstance(client.machine.error, TransferTimeout)
    assert "MISSION_COUNT after MISSION_REQUEST_LIST" in str(client.machine.error)
    assert t_end - t == pytest.approx(p.TransferConfig().give_up_s)
    lists = [m for m in client.sent if m.get_type() == "MISSION_REQUEST_LIST"]
    assert len(lists) > 6  # more re-sends than the fixed schedule, in the same time


def test_upload_of_a_dying_link_times_out_naming_the_item() -> None:
    link, client, server = pair()
    items = make_mission(20)
    link.send(client, client.machine.upload(items, 0.0), 0.0)
    now = 0.0
    while len(server.machine._session.items if server.machine._session else []) < 7:
        now = min(t for t in [link.next_time(), client.machine.next_deadline_s, server.machine.next_deadline_s] if t is not None)
        link.deliver_due(now)
    link.loss = 1.0
    old = server.machine.mission()
    run(link, [client], start_s=now)
    assert isinstance(client.machine.error, TransferTimeout) and "item 8 of 20" in str(client.machine.error)
    drain(link, start_s=now)
    assert server.machine.mission() == old and server.machine.state is p.ServerState.IDLE
    assert server.machine.stats.uploads_failed == 1


def test_lost_final_ack_is_recovered_by_resending_the_last_item() -> None:
    link, client, server = pair()
    items = make_mission(6)
    original_send = link.send

    def drop_first_accept(source: Endpoint, messages: list[Any], now_s: float) -> None:
        kept = []
        for m in messages:
            if m.get_type() == "MISSION_ACK" and source is server and not getattr(link, "dropped", False):
                link.dropped = True  # type: ignore[attr-defined]
                continue
            kept.append(m)
        original_send(source, kept, now_s)

    link.send = drop_first_accept  # type: ignore[method-assign]
    upload(link, client, items)
    assert client.machine.state is p.ClientState.DONE
    assert link.dropped  # type: ignore[attr-defined]
    # the ACK that got through is the vehicle's answer to the re-sent last item
    assert [m.type for m in server.sent if m.get_type() == "MISSION_ACK"] == [p.ACCEPTED]
    assert [m.seq for m in client.sent if m.get_type() == "MISSION_ITEM_INT"].count(5) == 2


def test_pipelined_download_keeps_several_requests_in_flight() -> None:
    link, client, server = pair(latency_s=0.005)
    items = make_mission(100)
    t = upload(link, client, items)
    t_end = download(link, client, now_s=t)
    assert first_difference(wire(items), list(client.machine.result().items)) is None
    # one item per round trip would take 100 x 10 ms; 16 in flight take a fraction of that
    assert t_end - t < 0.25 * 100 * 2 * 0.005
    link2, client2, server2 = pair(config=replace(p.TransferConfig(), window=1), latency_s=0.005)
    server2.machine.set_mission(wire(items))
    t2 = download(link2, client2)
    assert t2 == pytest.approx(101 * 2 * 0.005)


def test_adaptive_timeouts_make_a_lossy_link_fast_and_never_exceed_1500_ms() -> None:
    items = make_mission(300)
    times = {}
    for name, config in (("adaptive", p.TransferConfig()), ("spec", p.SPEC_CONFIG)):
        link, client, server = pair(config=config, seed=3, loss=0.1, latency_s=0.001)
        t = upload(link, client, items)
        t = download(link, client, now_s=t)
        assert client.machine.state is p.ClientState.DONE, client.machine.error
        times[name] = t
    assert times["adaptive"] < 0.05 * times["spec"]
    rtt = p.RttEstimator(p.TransferConfig())
    for sample in (5.0, 9.0, 30.0):
        rtt.sample(sample)
    assert rtt.timeout_s(0) == p.SPEC_TIMEOUT_S and rtt.timeout_s(5) == p.SPEC_TIMEOUT_S
    fast = p.RttEstimator(p.TransferConfig())
    fast.sample(0.0001)
    assert fast.timeout_s(0) == p.TransferConfig().min_timeout_s
    assert fast.timeout_s(10) == pytest.approx(4 * p.TransferConfig().min_timeout_s)


# ------------------------------------------------------------------------------------------
# Every MAV_MISSION_RESULT path


def _rejecting(code: int):
    def check(item: MissionItem) -> int:
        return code if item.seq == 2 else p.ACCEPTED

    return check


@pytest.mark.parametrize("code", p.ERROR_RESULTS)
def test_every_error_result_fails_the_upload_naming_the_code_and_keeps_the_old_mission(code: int) -> None:
    link, client, server = pair(server_kwargs={"check_item": _rejecting(code)})
    old = wire(make_mission(4, offset_m=100.0))
    server.machine.set_mission(old)
    upload(link, client, make_mission(10))
    err = client.machine.error
    assert isinstance(err, RemoteProtocolError)
    assert p.result_name(code) in str(err) and "at item 2 of 10" in str(err)
    assert list(server.machine.mission()) == old
    assert server.machine.state is p.ServerState.IDLE


@pytest.mark.parametrize(
    ("item", "code"),
    [
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, frame=mavlink.MAV_FRAME_LOCAL_NED), p.UNSUPPORTED_FRAME),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, param1=math.inf), p.INVALID_PARAM1),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, param2=-math.inf), mavlink.MAV_MISSION_INVALID_PARAM2),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, param3=math.inf), mavlink.MAV_MISSION_INVALID_PARAM3),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, param4=math.inf), mavlink.MAV_MISSION_INVALID_PARAM4),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, x=deg_to_e7(91.0)), p.INVALID_PARAM5_X),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, y=deg_to_e7(-181.0)), p.INVALID_PARAM6_Y),
        (MissionItem(seq=1, command=MAV_CMD_NAV_WAYPOINT, z=math.inf), p.INVALID_PARAM7),
    ],
)
def test_default_item_check_names_the_bad_field(item: MissionItem, code: int) -> None:
    assert p.default_item_check(item) == code
    link, client, server = pair()
    upload(link, client, [make_mission(1)[0], item])
    assert p.result_name(code) in str(client.machine.error)
    assert p.default_item_check(replace(item, param1=math.nan) if code != p.INVALID_PARAM1 else make_mission(2)[1]) in (code, p.ACCEPTED)


def test_nan_parameters_are_accepted_and_read_back_equal() -> None:
    link, client, server = pair()
    items = make_mission(4)
    items[2] = replace(items[2], param4=math.nan)  # yaw NaN: "keep current heading"
    t = upload(link, client, items)
    download(link, client, now_s=t)
    back = client.machine.result().items
    assert math.isnan(back[2].param4) and first_difference(wire(items), list(back)) is None


def test_no_space_for_a_too_long_mission_and_while_booting() -> None:
    link, client, server = pair(server_kwargs={"capacity": 10})
    upload(link, client, make_mission(11))
    assert "MAV_MISSION_NO_SPACE (4)" in str(client.machine.error) and "after MISSION_COUNT" in str(client.machine.error)
    server.machine.booting = True  # ArduPilot in BOOT answers NO_SPACE without requests
    upload(link, client, make_mission(3))
    assert "MAV_MISSION_NO_SPACE" in str(client.machine.error)
    assert not any(m.get_type() == "MISSION_REQUEST_INT" for m in server.sent)
    server.machine.booting = False
    upload(link, client, make_mission(3))
    assert client.machine.state is p.ClientState.DONE


def test_unsupported_mission_type_for_upload_download_and_clear() -> None:
    link, client, server = pair(server_kwargs={"mission_types": frozenset({0})})
    for op in ("upload", "download", "clear"):
        if op == "upload":
            link.send(client, client.machine.upload([], 0.0, mission_type=p.MISSION_TYPE_RALLY), 0.0)
        elif op == "download":
            link.send(client, client.machine.download(0.0, mission_type=p.MISSION_TYPE_RALLY), 0.0)
        else:
            link.send(client, client.machine.clear(0.0, mission_type=p.MISSION_TYPE_RALLY), 0.0)
        run(link, [client])
        assert isinstance(client.machine.error, RemoteProtocolError)
        assert "MAV_MISSION_UNSUPPORTED (3)" in str(client.machine.error) and str(client.machine.error).startswith(op)


def test_second_gcs_is_denied_while_the_first_uploads_and_downloads_see_the_old_mission() -> None:
    link = FakeLink(latency_s=0.002)
    server = link.add(Endpoint(p.MissionServer(system=1, component=1), 1, 1))
    old = wire(make_mission(5, offset_m=200.0))
    server.machine.set_mission(old)
    gcs_a = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, own_system=255), 255, 190))
    gcs_b = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, own_system=254), 254, 190))
    gcs_c = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, own_system=253), 253, 190))
    new = make_mission(50)
    link.send(gcs_a, gcs_a.machine.upload(new, 0.0), 0.0)
    link.send(gcs_b, gcs_b.machine.upload(make_mission(7), 0.01), 0.01)
    link.send(gcs_c, gcs_c.machine.download(0.01), 0.01)
    gcs_d = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, own_system=252), 252, 190))
    link.send(gcs_d, gcs_d.machine.clear(0.02), 0.02)
    run(link, [gcs_a, gcs_b, gcs_c, gcs_d])
    assert gcs_a.machine.state is p.ClientState.DONE
    assert "MAV_MISSION_DENIED (14)" in str(gcs_b.machine.error)
    assert "clear: vehicle answered MAV_MISSION_DENIED" in str(gcs_d.machine.error)
    # C read back during A's upload: the old mission whole, not a mix
    assert list(gcs_c.machine.result().items) == [replace(i, current=int(i.seq == 0)) for i in old]
    assert list(server.machine.mission()) == wire(new)
    assert server.machine.stats.denied == 2


def test_vehicle_timeout_cancels_with_operation_cancelled_and_the_gcs_reports_it() -> None:
    link, client, server = pair()
    old = wire(make_mission(3))
    server.machine.set_mission(old)
    # a GCS that asks to upload and then falls silent: only the vehicle's timers run
    msg = mavlink.MAVLink_mission_count_message(1, 1, 10, 0)
    msg.pack(client.packer)
    link.send(server, server.machine.receive(msg, 0.0), 0.0)
    drain(link)
    assert server.sent[-1].get_type() == "MISSION_ACK" and server.sent[-1].type == p.OPERATION_CANCELLED
    assert list(server.machine.mission()) == old
    # a GCS in the middle of an upload is told so in one line
    machine = p.MissionClient(target_system=1, target_component=1)
    machine.upload(make_mission(10), 0.0)
    ack = mavlink.MAVLink_mission_ack_message(255, 190, p.OPERATION_CANCELLED, 0)
    ack.pack(server.packer)
    machine.receive(ack, 1.0)
    assert "MAV_MISSION_OPERATION_CANCELLED (15)" in str(machine.error)


def test_gcs_cancel_stops_the_vehicle_and_keeps_its_old_mission() -> None:
    link, client, server = pair()
    old = wire(make_mission(3))
    server.machine.set_mission(old)
    link.send(client, client.machine.upload(make_mission(30), 0.0), 0.0)
    now = 0.0
    for _ in range(20):
        now = link.next_time() or now
        link.deliver_due(now)
    assert server.machine.state is p.ServerState.RECEIVING
    link.send(client, client.machine.cancel(now), now)
    run(link, [client], start_s=now)
    link.deliver_due(now + 1)
    assert isinstance(client.machine.error, LocalProtocolError) and "cancelled" in str(client.machine.error)
    assert server.machine.state is p.ServerState.IDLE and list(server.machine.mission()) == old


def test_invalid_sequence_both_ways() -> None:
    server = p.MissionServer(system=1, component=1)
    server.set_mission(make_mission(3))
    req = mavlink.MAVLink_mission_request_int_message(1, 1, 3, 0)
    req.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
    [answer] = server.receive(req, 0.0)
    assert answer.get_type() == "MISSION_ACK" and answer.type == p.INVALID_SEQUENCE
    client = p.MissionClient(target_system=1, target_component=1)
    client.upload(make_mission(3), 0.0)
    bad = mavlink.MAVLink_mission_request_int_message(255, 190, 7, 0)
    bad.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    [nack] = client.receive(bad, 0.1)
    assert nack.type == p.INVALID_SEQUENCE and "requested item 7 of a 3-item mission" in str(client.error)
    # a vehicle refusing a download names the code too
    down = p.MissionClient(target_system=1, target_component=1)
    down.download(0.0)
    count = mavlink.MAVLink_mission_count_message(255, 190, 3, 0)
    count.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    down.receive(count, 0.01)
    ack = mavlink.MAVLink_mission_ack_message(255, 190, p.INVALID_SEQUENCE, 0)
    ack.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    down.receive(ack, 0.02)
    assert "download: vehicle answered MAV_MISSION_INVALID_SEQUENCE (13) after 0 of 3 items" in str(down.error)


def test_invalid_sequence_answering_a_duplicate_item_does_not_end_the_upload() -> None:
    """ArduPilot answers an item it did not ask for with INVALID_SEQUENCE and keeps waiting for
    the one it asked for: when our timer re-sent an item it already had, the upload goes on."""
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def from_vehicle(msg: Any) -> Any:
        msg.pack(vehicle)
        return msg

    client = p.MissionClient(target_system=1, target_component=1)
    items = make_mission(3)
    client.upload(items, 0.0)
    [sent0] = client.receive(from_vehicle(mavlink.MAVLink_mission_request_message(255, 190, 0, 0)), 0.01)
    assert sent0.seq == 0
    [again] = client.poll(client.next_deadline_s or 0.0)  # the next request is late: item 0 again
    assert again.get_type() == "MISSION_ITEM_INT" and again.seq == 0
    now = (client.next_deadline_s or 0.0) - 1e-3
    [sent1] = client.receive(from_vehicle(mavlink.MAVLink_mission_request_message(255, 190, 1, 0)), now)
    assert sent1.seq == 1
    assert client.receive(from_vehicle(mavlink.MAVLink_mission_ack_message(255, 190, p.INVALID_SEQUENCE, 0)), now) == []
    assert client.busy and client.error is None
    [sent2] = client.receive(from_vehicle(mavlink.MAVLink_mission_request_message(255, 190, 2, 0)), now)
    client.receive(from_vehicle(mavlink.MAVLink_mission_ack_message(255, 190, p.ACCEPTED, 0)), now)
    assert sent2.seq == 2 and client.done and client.error is None and len(client.result().items) == 3
    # a second INVALID_SEQUENCE with no duplicate behind it is the vehicle refusing
    other = p.MissionClient(target_system=1, target_component=1)
    other.upload(items, 0.0)
    other.receive(from_vehicle(mavlink.MAVLink_mission_request_message(255, 190, 0, 0)), 0.01)
    other.receive(from_vehicle(mavlink.MAVLink_mission_ack_message(255, 190, p.INVALID_SEQUENCE, 0)), 0.02)
    assert "vehicle answered MAV_MISSION_INVALID_SEQUENCE (13) at item 0 of 3" in str(other.error)


def test_a_stale_accepted_ack_does_not_complete_a_partial_upload() -> None:
    client = p.MissionClient(target_system=1, target_component=1)
    client.upload(make_mission(5), 0.0)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    req = mavlink.MAVLink_mission_request_int_message(255, 190, 0, 0)
    req.pack(vehicle)
    client.receive(req, 0.01)
    ack = mavlink.MAVLink_mission_ack_message(255, 190, p.ACCEPTED, 0)
    ack.pack(vehicle)
    assert client.receive(ack, 0.02) == [] and client.state is p.ClientState.UPLOADING


def test_out_of_sequence_items_are_re_requested_without_multiplying() -> None:
    server = p.MissionServer(system=1, component=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    items = make_mission(5)

    def frame(msg: Any) -> Any:
        msg.pack(gcs)
        return msg

    [req0] = server.receive(frame(mavlink.MAVLink_mission_count_message(1, 1, 5, 0)), 0.0)
    assert req0.seq == 0
    [req] = server.receive(frame(items[2].to_mavlink(1, 1)), 1.0)  # ahead of sequence
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0
    assert server.receive(frame(items[3].to_mavlink(1, 1)), 1.0) == []  # rate-limited: just re-requested
    [req1] = server.receive(frame(items[0].to_mavlink(1, 1)), 1.1)
    assert req1.seq == 1
    assert server.receive(frame(items[0].to_mavlink(1, 1)), 1.1) == []  # a duplicate right after
    assert server.mission() == ()  # nothing replaced before the whole mission is in


def test_local_misuse_raises_local_protocol_error() -> None:
    client = p.MissionClient(target_system=1, target_component=1)
    client.upload(make_mission(3), 0.0)
    with pytest.raises(LocalProtocolError, match="while sent MISSION_COUNT"):
        client.download(0.1)
    with pytest.raises(LocalProtocolError, match="numbered 0..n-1"):
        p.MissionClient(target_system=1).upload([make_mission(3)[2]], 0.0)
    with pytest.raises(LocalProtocolError, match="float32"):
        p.MissionClient(target_system=1).upload([MissionItem(seq=0, command=16, param1=1e39)], 0.0)
    with pytest.raises(LocalProtocolError, match="no finished operation"):
        p.MissionClient(target_system=1).result()
    with pytest.raises(LocalProtocolError, match="window"):
        p.TransferConfig(window=0)


def test_transition_tables_cover_every_active_state() -> None:
    client_states = {s for s, _ in p.MissionClient.TRANSITIONS}
    assert client_states == set(p.ClientState)
    for state in (p.ClientState.SENT_COUNT, p.ClientState.UPLOADING, p.ClientState.SENT_LIST, p.ClientState.DOWNLOADING, p.ClientState.CLEARING):
        assert (state, p.Timer) in p.MissionClient.TRANSITIONS and (state, p.Cancel) in p.MissionClient.TRANSITIONS
    server_events = {e for _, e in p.MissionServer.TRANSITIONS}
    assert server_events == {p.Count, p.Item, p.Ack, p.RequestList, p.Request, p.ClearAll, p.Timer}


def test_progress_callback_reports_each_item() -> None:
    seen: list[tuple[str, int, int]] = []
    link = FakeLink()
    server = link.add(Endpoint(p.MissionServer(system=1, component=1), 1, 1))
    client = link.add(Endpoint(p.MissionClient(target_system=1, target_component=1, progress=lambda pr: seen.append((pr.stage, pr.step, pr.total))), 255, 190))
    t = upload(link, client, make_mission(4))
    download(link, client, now_s=t)
    assert seen[0] == ("upload", 0, 4) and ("upload", 4, 4) in seen and seen[-1] == ("download", 4, 4)
    changes: list[int] = []
    server.machine.on_change = lambda mt, items, now: changes.append(len(items))
    upload(link, client, make_mission(6))
    assert changes == [6]
