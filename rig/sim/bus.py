"""In-process CAN bus for the lockstep simulated rig (a python-can ``BusABC``).

The simulated rig's buses are configured as python-can interface ``virtual``.  python-can's own
``VirtualBus`` deep-copies every frame and takes a queue lock per receiver (~6.5 us per send,
~1.3 us per empty ``recv(0)``, measured), which alone would eat most of a 100 us tick budget at
~10 frames per tick.  ``LockstepBus`` has the same semantics for a single-threaded lockstep world
- every frame sent on a channel is queued, in send order, on every *other* endpoint of that
channel - but shares the (never mutated) ``can.Message`` and uses plain deques (<1 us per frame).
Which endpoints get a frame depends only on its id and on the channel's endpoints (bus-off,
acceptance filters), which change a few times a run: each sender keeps the receiving queues per id
(``_routes``) and any change of the channel drops every endpoint's routes.
``rig.sim_bus = "python-can"`` (see ``rig.backends.open_rig``) switches back to python-can's
VirtualBus to cross-check the drivers against the stock interface.

Bus-level faults (``rig/sim/faults.py``): ``set_bus_off()`` puts one endpoint (the rig PC's
controller) in bus-off: its sends raise ``can.CanOperationError`` like socketcan's ENOBUFS /
ENETDOWN, it receives nothing, and one error frame (``CAN_ERR_BUSOFF``, arbitration id 0x040 as
socketcan reports it) is queued for it. ``interface_down()`` takes the rig PC's interface away (link
down, adapter unplugged): its sends and receives raise ``can.CanOperationError`` with socketcan's
texts and errno (ENETDOWN), on a ``LockstepBus`` and on python-can's VirtualBus alike.

``after_send`` (optional callable) runs after each send; the rig uses it during start-up so that a
blocking SDO request of canopen's client is answered synchronously by the emulator (see
``rig.rig.Rig.start``).
"""

from __future__ import annotations

import time
from collections import deque

import can

_channels: dict[str, list[LockstepBus]] = {}

CAN_ERR_BUSOFF = 0x040
ENETDOWN = 100  # errno of socketcan's send / recv once the interface is down


def _network_down(what: str) -> can.CanOperationError:
    return can.CanOperationError(f"{what}: Network is down", ENETDOWN)


def interface_down(bus: can.BusABC) -> None:
    """Every later send and receive on `bus` raises as socketcan's do when the interface went away."""
    if isinstance(bus, LockstepBus):
        bus.is_down = True
        bus.is_bus_off = True  # nothing more is queued for it
        bus._q.clear()
        return

    def send(msg, timeout=None):
        raise _network_down("Failed to transmit")

    def recv(timeout=None):
        raise _network_down("Error receiving")

    bus.send, bus.recv = send, recv  # python-can's VirtualBus has no such state of its own


class _Routing:
    """An endpoint setting that decides which frames reach whom: setting it drops the channel's
    routes (the value is kept as ``_<name>``)."""

    def __set_name__(self, owner, name: str) -> None:
        self.attr = "_" + name

    def __get__(self, bus, owner=None):
        return self if bus is None else getattr(bus, self.attr)

    def __set__(self, bus, value) -> None:
        setattr(bus, self.attr, value)
        bus._changed()


class LockstepBus(can.BusABC):
    """In-process CAN endpoint; `clock` (optional) stamps frames with rig time."""

    def __init__(self, channel: str = "lockstep", clock=None, receive_own_messages: bool = False, **kwargs):
        self.channel_info = f"lockstep:{channel}"
        self._channel = str(channel)
        self.clock = clock
        self._receive_own_messages = receive_own_messages
        self._q: deque[can.Message] = deque()
        self._routes: dict[int, tuple[deque, ...]] = {}  # CAN id -> the queues a frame goes to
        self._is_bus_off = False
        self.is_down = False  # the interface went away (interface_down)
        self._accept: frozenset | None = None
        self.after_send = None
        self._peers = _channels.setdefault(self._channel, [])
        self._peers.append(self)
        self._changed()
        self._is_shutdown = False
        super().__init__(channel=channel, **kwargs)

    def _changed(self) -> None:
        """Who receives what on this channel changed: every sender routes anew."""
        for peer in self._peers:
            peer._routes.clear()

    def _route(self, aid: int) -> tuple[deque, ...]:
        qs = tuple(peer._q for peer in self._peers
                   if (peer is not self or self._receive_own_messages) and not peer._is_bus_off
                   and (peer._accept is None or aid in peer._accept))
        self._routes[aid] = qs
        return qs

    receive_own_messages = _Routing()
    is_bus_off = _Routing()
    accept = _Routing()  # hardware acceptance filter (frozenset of CAN ids), None = all

    # python-can API -------------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_bus_off:
            if self.is_down:
                raise _network_down("Failed to transmit")
            raise can.CanOperationError("bus-off: CAN controller is in bus-off state", 105)
        if self.clock is not None:
            msg.timestamp = self.clock.now()
        qs = self._routes.get(msg.arbitration_id)
        if qs is None:
            qs = self._route(msg.arbitration_id)
        for q in qs:
            q.append(msg)
        if self.after_send is not None:
            self.after_send()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        q = self._q
        if q:
            return q.popleft()
        if self.is_down:
            raise _network_down("Error receiving")
        if not timeout:
            return None
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            time.sleep(0.0005)
            if q:
                return q.popleft()
        return None

    def _recv_internal(self, timeout):
        return self.recv(timeout), False

    def set_accept(self, ids) -> None:
        """Acceptance filter like a CAN controller's: only these ids are queued (None = all)."""
        self.accept = None if ids is None else frozenset(ids)

    def pending(self) -> int:
        return len(self._q)

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self._is_shutdown = True
        try:
            self._peers.remove(self)
        except ValueError:
            pass
        self._changed()
        if not self._peers:
            _channels.pop(self._channel, None)
        super().shutdown()

    # faults ---------------------------------------------------------------------------------------
    def set_bus_off(self) -> None:
        if self.is_bus_off:
            return
        self._q.clear()
        self._q.append(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8),
                                   timestamp=self.clock.now() if self.clock else 0.0))
        self.is_bus_off = True

    @property
    def state(self) -> can.BusState:
        return can.BusState.ERROR if self.is_bus_off else can.BusState.ACTIVE

    @state.setter
    def state(self, new_state) -> None:
        pass
