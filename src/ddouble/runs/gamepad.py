"""A gamepad as the operator's input (``ddouble teleop --gamepad``), read through Linux evdev.

The map (:data:`PAD_HELP`), for an Xbox-style pad (a Logitech F710 in XInput mode, an Xbox
pad on the ``xpad`` driver, most others in their default mode):

* hold **LB** (the enable, or dead-man, button) to drive; let go and the command is a stop;
* **left stick**: forward/back and sideways, as a fraction of the operator's limits;
* **right stick**, left/right: turn;
* **d-pad** up/down: body height ±1 cm;
* **A**: stop (zero velocity, until the sticks have been back in the centre);
* **Start**: quit (a stop is sent first).

Stick deflections below 10 % of their travel count as centred.  The codes are the Linux
input ABI (``linux/input-event-codes.h``), which every driver of these pads reports; the
ranges come from the device (its ``absinfo``), so pads with other ranges map the same.

:class:`PadMapper` turns input events into :class:`~ddouble.runs.teleop.PadReading` (no
device needed: the tests feed it events); :class:`EvdevGamepad` is the
:class:`~ddouble.runs.teleop.InputSource` that reads a device with the ``evdev`` package
(the ``gamepad`` extra).  Not yet verified against a physical pad on this project's
machines (they have none): the map follows the drivers' documented codes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ddouble.runs.teleop import InputSource, PadReading

# Linux input event types and codes (linux/input-event-codes.h, a stable ABI).
EV_KEY, EV_ABS = 1, 3
ABS_X, ABS_Y, ABS_RX, ABS_HAT0Y = 0, 1, 3, 17
BTN_SOUTH, BTN_TL, BTN_START = 304, 310, 315
#: The axes the map reads.
PAD_AXES = (ABS_X, ABS_Y, ABS_RX, ABS_HAT0Y)
PAD_HELP = (
    "hold LB to drive · left stick forward/back, sideways · right stick turn · "
    "d-pad up/down body height · A stop · Start quit"
)
GAMEPAD_HINT = "the gamepad needs evdev: pip install 'ddouble[gamepad]'"
EV_SYN, SYN_DROPPED = 0, 3


class GamepadLost(OSError):
    """The gamepad stopped answering (unplugged): the teleop sends a stop and ends."""


class PadMapper:
    """Input events → :class:`PadReading`, by the map of the module docstring.

    Args:
        ranges: axis code → (min, max) raw values, for the sticks (the d-pad is −1/0/+1).
        deadzone: deflections below this fraction of the half-travel count as centred.
    """

    def __init__(self, ranges: Mapping[int, tuple[int, int]], deadzone: float = 0.1) -> None:
        if not 0.0 <= deadzone < 1.0:
            raise ValueError(f"deadzone must be in [0, 1), got {deadzone}")
        for code in (ABS_X, ABS_Y, ABS_RX):
            if code not in ranges:
                raise ValueError(f"the gamepad has no axis {code} (a left and a right stick)")
            lo, hi = ranges[code]
            if not hi > lo:
                raise ValueError(f"axis {code} has an empty range {lo}..{hi}")
        self.ranges = dict(ranges)
        self.deadzone = deadzone
        self._raw: dict[int, int] = {c: (lo + hi) // 2 for c, (lo, hi) in self.ranges.items()}
        self._enabled = False
        self._steps = 0
        self._stop = False
        self._quit = False
        self._changed = False

    def _frac(self, code: int) -> float:
        lo, hi = self.ranges[code]
        half = (hi - lo) / 2.0
        x = (self._raw[code] - (lo + hi) / 2.0) / half
        x = max(-1.0, min(1.0, x))
        if abs(x) < self.deadzone:
            return 0.0
        return (abs(x) - self.deadzone) / (1.0 - self.deadzone) * (1.0 if x > 0 else -1.0)

    def feed(self, ev_type: int, code: int, value: int) -> None:
        """One input event (others than the map's are ignored)."""
        if ev_type == EV_ABS and code == ABS_HAT0Y:
            if value:  # pressed: up is −1 on every driver
                self._steps += -1 if value < 0 else 1
                self._changed = True
        elif ev_type == EV_ABS and code in self.ranges:
            self._raw[code] = int(value)
            self._changed = True
        elif ev_type == EV_KEY and code == BTN_TL:
            self._enabled = bool(value)
            self._changed = True
        elif ev_type == EV_KEY and code == BTN_SOUTH and value:
            self._stop = self._changed = True
        elif ev_type == EV_KEY and code == BTN_START and value:
            self._quit = self._changed = True

    def reading(self) -> PadReading | None:
        """Where the controls are, if anything changed since the last call (None if not);
        the d-pad steps and the stop/quit presses are consumed."""
        if not self._changed:
            return None
        stop = self._stop
        if stop and not any(self._frac(c) for c in (ABS_X, ABS_Y, ABS_RX)):
            self._stop = False  # an A press lasts until the sticks are back in the centre
        out = PadReading(
            vx=-self._frac(ABS_Y),  # stick up is negative
            vy=-self._frac(ABS_X),  # stick left is negative; +y is left
            yaw=-self._frac(ABS_RX),  # left is counter-clockwise
            enabled=self._enabled,
            height_steps=-self._steps,  # d-pad up (−1) raises the body
            stop=stop,
            quit=self._quit,
        )
        self._steps = 0
        self._changed = False
        return out


def find_gamepad(list_devices: Any, open_device: Any) -> Any:
    """The first input device with two sticks and the enable button, opened."""
    for path in list_devices():
        dev = open_device(path)
        caps = dev.capabilities()
        axes = {a[0] if isinstance(a, tuple) else a for a in caps.get(EV_ABS, [])}
        keys = set(caps.get(EV_KEY, []))
        if {ABS_X, ABS_Y, ABS_RX} <= axes and BTN_TL in keys:
            return dev
        dev.close()  # (not a gamepad)
    raise OSError(
        "no gamepad found under /dev/input (two sticks and an LB button); plug one in, or "
        "name it: --gamepad /dev/input/eventN (you need read access to it)"
    )


class EvdevGamepad(InputSource):
    is_pad = True

    """A gamepad read through ``evdev``.

    Args:
        path: the device (``/dev/input/eventN``); None: the first gamepad found.
        device: an already-open device (``evdev.InputDevice`` or a stand-in with
            ``fileno``, ``read``, ``absinfo``, ``capabilities``, ``close``), instead of
            ``path``.

    Raises:
        OSError: evdev is missing, no gamepad is found, or the device cannot be opened.
    """

    def __init__(self, path: str | None = None, *, device: Any = None) -> None:
        if device is None:
            try:
                import evdev
            except ImportError:
                raise OSError(GAMEPAD_HINT) from None
            if not path:
                device = find_gamepad(evdev.list_devices, evdev.InputDevice)
            else:
                try:
                    device = evdev.InputDevice(path)
                except OSError as exc:
                    raise OSError(
                        f"cannot open the gamepad {path}: {exc.strerror or exc}"
                    ) from None
        self._device = device
        try:
            ranges = {}
            for code in PAD_AXES[:3]:
                info = device.absinfo(code)
                ranges[code] = (int(info.min), int(info.max))
            self.mapper = PadMapper(ranges)
        except (ValueError, OSError) as exc:
            self.close()
            raise OSError(f"{getattr(device, 'path', 'the device')}: {exc}") from None
        self.name = str(getattr(device, "name", "gamepad"))

    def _resync(self) -> None:
        """After the kernel dropped events (SYN_DROPPED), read the controls' state anew,
        so that a lost LB release cannot keep the robot driving."""
        active = set(getattr(self._device, "active_keys", list)())
        self.mapper.feed(EV_KEY, BTN_TL, int(BTN_TL in active))
        for code in (ABS_X, ABS_Y, ABS_RX):
            self.mapper.feed(EV_ABS, code, int(self._device.absinfo(code).value))

    def read(self, timeout_s: float) -> list[str | PadReading]:
        """Readings since the last call.

        Raises:
            GamepadLost: the gamepad was unplugged (the teleop sends a stop and ends).
        """
        import select

        try:
            ready, _, _ = select.select([self._device.fileno()], [], [], timeout_s)
            if ready:
                for ev in self._device.read():
                    if ev.type == EV_SYN and ev.code == SYN_DROPPED:
                        self._resync()
                    else:
                        self.mapper.feed(ev.type, ev.code, ev.value)
        except BlockingIOError:
            pass
        except OSError as exc:
            raise GamepadLost(f"gamepad lost ({exc})") from None
        reading = self.mapper.reading()
        return [reading] if reading is not None else []

    def close(self) -> None:
        try:
            self._device.close()
        except OSError:
            pass
