"""An Azure Kinect or Orbbec Femto as a live camera, through the Body Tracking SDK.

Two parts, kept apart so the part that can be tested without a camera is nearly all of it:

- :func:`frame_from_bodies` (with :class:`BodySlots`): the Body Tracking SDK's bodies of one
  capture (joint positions in millimetres in the Azure Kinect depth camera frame, x right,
  y down, z forward; K4ABT confidence levels) to a :class:`~skelfuse.model.frames.CameraFrame`
  in metres in the Kinect v2 camera convention (x to the sensor's left, y up, z forward),
  with tracking states 0/1/2 and a fixed number of body slots that each body keeps while it
  is seen. The conversion is the one :mod:`skelfuse.io.azure_json` applies to recordings
  (:func:`~skelfuse.io.azure_json.azure_to_camera`,
  :data:`~skelfuse.io.azure_json.CONFIDENCE_TO_STATE`), and the slots follow the same rule
  as :func:`~skelfuse.model.recording.assign_slots`, so a live stream and a recording of it
  give the same arrays.
- :class:`AzureCamera`: the device loop over the ``pykinect_azure`` wrapper (the ``azure``
  extra), imported only when a camera is opened. It reads each body frame into plain arrays
  and hands them to :func:`frame_from_bodies`; nothing else happens in it.

Orbbec Femto Bolt / Mega cameras speak the same API through Orbbec's K4A wrapper library
(``libk4a`` built on the Orbbec SDK): point ``k4a_library`` at it.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import logging
import math
from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple

import numpy as np

from ..errors import InputError
from ..io.azure_json import CONFIDENCE_TO_STATE, azure_to_camera
from ..model.frames import CameraFrame
from ..model.skeletons import AZURE_KINECT

__all__ = [
    "DEFAULT_SLOTS",
    "FPS_CHOICES",
    "AzureCamera",
    "BodySlots",
    "SdkBody",
    "frame_from_bodies",
]

logger = logging.getLogger(__name__)

#: Body slots of a frame: the Body Tracking SDK tracks at most six people
#: (``K4ABT_MAX_BODY`` in its ``k4abttypes.h``).
DEFAULT_SLOTS = 6
#: Frame rates the depth camera runs at in NFOV unbinned mode.
FPS_CHOICES = (5, 15, 30)
#: The Python module of the ``azure`` extra (PyPI ``pykinect-azure``).
WRAPPER_MODULE = "pykinect_azure"

_N_JOINTS = AZURE_KINECT.n_joints  # 32, the K4ABT_JOINT_COUNT, in the SDK's joint order

_INSTALL = (
    "the Azure Kinect source needs the Azure Kinect Sensor SDK and Body Tracking SDK (or "
    "Orbbec's K4A wrapper for Femto cameras with the Body Tracking SDK), then "
    "pip install 'skelfuse[azure]'"
)


class SdkBody(NamedTuple):
    """One body of one capture as the Body Tracking SDK reports it.

    Attributes
    ----------
    body_id:
        The SDK's body id (``k4abt_frame_get_body_id``), stable while the body is tracked.
    positions_mm:
        ``(32, 3)`` joint positions in millimetres in the Azure Kinect depth camera frame
        (x right, y down, z forward), joints in the SDK's ``k4abt_joint_id_t`` order.
    confidence:
        ``(32,)`` integer K4ABT confidence levels: 0 NONE (out of view or occluded; the
        position is a guess), 1 LOW (predicted), 2 MEDIUM, 3 HIGH.
    """

    body_id: int
    positions_mm: Any
    confidence: Any


class BodySlots:
    """Gives each body a slot it keeps while it is seen, at most ``n_slots`` at once.

    The rule is :func:`~skelfuse.model.recording.assign_slots`' applied one frame at a time:
    a body that leaves frees its slot, a new body takes the lowest free slot, in the order
    the SDK listed the bodies. When more bodies are present than slots, the bodies already
    holding a slot keep it and the newcomers are dropped (logged once per body id): a seventh
    person walking in must not stop a live camera.

    Parameters
    ----------
    n_slots:
        Number of slots, 1 or more (default :data:`DEFAULT_SLOTS`, the SDK's maximum).
    """

    def __init__(self, n_slots: int = DEFAULT_SLOTS) -> None:
        if type(n_slots) is not int or n_slots < 1:
            raise InputError(f"body slots must be a whole number, 1 or more, got {n_slots!r}")
        self.n_slots = n_slots
        self.slot_of: dict[int, int] = {}
        self.dropped: set[int] = set()

    def assign(self, body_ids: Sequence[int]) -> list[int | None]:
        """The slot of each body id of one frame (same order), ``None`` for a dropped body."""
        present = set(body_ids)
        self.slot_of = {b: s for b, s in self.slot_of.items() if b in present}
        self.dropped &= present
        used = set(self.slot_of.values())
        free = (s for s in range(self.n_slots) if s not in used)
        slots: list[int | None] = []
        for body in body_ids:
            if body not in self.slot_of:
                slot = next(free, None)
                if slot is None:
                    if body not in self.dropped:
                        logger.warning("body %d dropped: all %d body slots are taken",
                                       body, self.n_slots)
                        self.dropped.add(body)
                    slots.append(None)
                    continue
                self.slot_of[body] = slot
            slots.append(self.slot_of[body])
        return slots


def frame_from_bodies(
    bodies: Sequence[SdkBody | tuple], slots: BodySlots, time: float = math.nan
) -> CameraFrame:
    """Convert the Body Tracking SDK's bodies of one capture to a camera frame.

    Parameters
    ----------
    bodies:
        The capture's bodies in the order the SDK listed them, each an :class:`SdkBody` or a
        tuple ``(body_id, positions_mm (32, 3), confidence (32,))``: millimetres in the Azure
        Kinect depth camera frame (x right, y down, z forward), K4ABT levels 0 to 3.
    slots:
        The camera's :class:`BodySlots`, carried from frame to frame (updated here).
    time:
        The capture's time in seconds (the device timestamp), stored as ``CameraFrame.time``.

    Returns
    -------
    :class:`~skelfuse.model.frames.CameraFrame` with ``positions`` ``(S, 32, 3)`` float64
    metres in the Kinect v2 camera convention (x to the sensor's left, y up, z forward; NaN
    in empty slots), ``states`` ``(S, 32)`` uint8 (NONE 0, LOW 1, MEDIUM and HIGH 2, as
    :data:`~skelfuse.io.azure_json.CONFIDENCE_TO_STATE` maps them; 0 in empty slots) and
    ``body_ids`` ``(S,)`` int64 (-1 for an empty slot), ``S = slots.n_slots``.

    Raises :class:`InputError` for a body whose arrays have other shapes than 32 joints,
    non-finite positions, confidence levels outside 0 to 3, or an id listed twice.
    """
    checked = [_checked_body(body, k) for k, body in enumerate(bodies)]
    ids = [body_id for body_id, _, _ in checked]
    if len(set(ids)) != len(ids):
        twice = next(b for i, b in enumerate(ids) if b in ids[:i])
        raise InputError(f"body id {twice} appears twice in one capture")
    n = slots.n_slots
    positions = np.full((n, _N_JOINTS, 3), np.nan)
    states = np.zeros((n, _N_JOINTS), dtype=np.uint8)
    body_ids = np.full(n, -1, dtype=np.int64)
    for (body_id, positions_mm, confidence), slot in zip(checked, slots.assign(ids),
                                                          strict=True):
        if slot is None:
            continue
        positions[slot] = azure_to_camera(positions_mm)
        states[slot] = CONFIDENCE_TO_STATE[confidence]
        body_ids[slot] = body_id
    return CameraFrame(positions=positions, states=states, body_ids=body_ids,
                       time=float(time))


def _checked_body(body: SdkBody | tuple, k: int) -> tuple[int, np.ndarray, np.ndarray]:
    """``(body_id, positions_mm (32, 3) float64, confidence (32,) intp)`` of one body."""
    try:
        body_id, positions_mm, confidence = body
    except (TypeError, ValueError):
        raise InputError(f"body {k} of the capture is not (body_id, positions_mm, "
                         f"confidence): got {type(body).__name__}") from None
    if isinstance(body_id, bool) or not isinstance(body_id, int | np.integer) or body_id < 0:
        raise InputError(f"body {k} of the capture has id {body_id!r}, expected a whole "
                         "number, 0 or more")
    body_id = int(body_id)
    positions = np.asarray(positions_mm, dtype=np.float64)
    if positions.shape != (_N_JOINTS, 3):
        raise InputError(f"body {body_id}: positions expected ({_N_JOINTS}, 3) millimetres, "
                         f"got {positions.shape}")
    if not np.isfinite(positions).all():
        joint = AZURE_KINECT.joint_names[int(np.argwhere(~np.isfinite(positions))[0][0])]
        raise InputError(f"body {body_id}: position of {joint} is not finite")
    levels = np.asarray(confidence)
    if levels.shape != (_N_JOINTS,):
        raise InputError(f"body {body_id}: confidence expected ({_N_JOINTS},) levels, got "
                         f"{levels.shape}")
    if levels.dtype.kind not in "iu" or ((levels < 0) | (levels >= len(CONFIDENCE_TO_STATE))).any():
        bad = levels.tolist()
        raise InputError(f"body {body_id}: confidence levels must be 0 (none), 1 (low), "
                         f"2 (medium) or 3 (high), got {bad}")
    return body_id, positions, levels.astype(np.intp)


# --------------------------------------------------------------------------------------
# The device


@contextlib.contextmanager
def _sdk_call(what: str):
    """Turn the wrapper's way of failing into an :class:`InputError` saying ``what`` failed.

    ``pykinect_azure`` prints a message and calls ``sys.exit(1)`` when a native library is
    missing or an SDK call fails (its ``VERIFY``); a camera node must report that as one
    line, not vanish. Its printed message is caught and put into the error. Only start-up
    calls go through here: redirecting ``sys.stdout`` is process-wide, so the per-capture
    calls catch the exit without it (see :meth:`AzureCamera.frames`).
    """
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            yield
    except (SystemExit, OSError) as error:
        said = " ".join(printed.getvalue().split()) or str(error)
        raise InputError(f"{what} failed: {said}") from None


def _load_wrapper(k4a_library: str | None, k4abt_library: str | None) -> Any:
    """Import ``pykinect_azure`` and load the Sensor and Body Tracking SDK libraries."""
    try:
        wrapper = importlib.import_module(WRAPPER_MODULE)
    except ImportError as error:
        raise InputError(f"{_INSTALL} ({error})") from None
    with _sdk_call(f"{_INSTALL}; loading the native SDK libraries"):
        try:
            wrapper.initialize_libraries(module_k4a_path=k4a_library,
                                         module_k4abt_path=k4abt_library, track_body=True)
        except (ImportError, AttributeError) as error:
            raise InputError(f"{_INSTALL} ({error})") from None
    return wrapper


def _read_body(body_frame: Any, index: int) -> SdkBody:
    """Body ``index`` of a ``pykinect_azure`` body frame as plain arrays."""
    joints = body_frame.get_body(index).joints
    positions = np.array([(j.position.x, j.position.y, j.position.z) for j in joints])
    confidence = np.array([int(j.confidence_level) for j in joints], dtype=np.intp)
    return SdkBody(int(body_frame.get_body_id(index)), positions, confidence)


def _device_time_us(body_frame: Any, capture: Any) -> int:
    """The capture's device timestamp in µs (centre of the depth exposure, device clock).

    Some releases of the wrapper wrap the body frame's timestamp in an ``Image`` by mistake;
    then the depth image of the capture, which the body frame was computed from, gives it.
    """
    stamp = body_frame.get_device_timestamp_usec()
    if isinstance(stamp, int | np.integer):
        return int(stamp)
    return int(capture.get_depth_image_object().get_device_timestamp_usec())


class AzureCamera:
    """An Azure Kinect, or an Orbbec Femto through Orbbec's K4A wrapper, as a live camera.

    Constructing it loads the wrapper and the native SDKs and opens the device briefly to
    read its serial number (so the stream can be named before it starts); :meth:`frames`
    opens it for good. Missing software or no device raises a one-line :class:`InputError`.

    Parameters
    ----------
    device_index:
        Which connected device (0 for the first).
    fps:
        Depth frame rate, one of :data:`FPS_CHOICES`; the depth mode is NFOV unbinned
        (640 × 576, 0.5–3.86 m), the colour camera is off.
    name:
        Stream name; default ``azure-<serial>``.
    slots:
        Body slots per frame (default 6, the SDK's maximum; see :class:`BodySlots`).
    latency:
        Seconds from a capture to its body frame leaving the tracker, if measured on this
        machine; the node subtracts it from the arrival time. 0 means unknown and not
        compensated: the lag depends on the tracker's processing mode (CUDA, DirectML, CPU)
        and the GPU, and no figure is published for it.
    orbbec:
        The device is an Orbbec Femto (sets ``manufacturer`` and ``model``); pass the K4A
        wrapper's library as ``k4a_library``.
    k4a_library, k4abt_library:
        Paths of ``libk4a`` / ``k4a.dll`` and ``libk4abt`` / ``k4abt.dll``; default the
        wrapper's own search (the SDKs' standard install locations).

    Attributes
    ----------
    name, source_id (the serial number), skeleton (``"azure_kinect"``), slots, rate (Hz),
    latency (s), manufacturer, model.
    """

    skeleton = AZURE_KINECT.name

    def __init__(
        self,
        device_index: int = 0,
        *,
        fps: int = 30,
        name: str | None = None,
        slots: int = DEFAULT_SLOTS,
        latency: float = 0.0,
        orbbec: bool = False,
        k4a_library: str | None = None,
        k4abt_library: str | None = None,
    ) -> None:
        if fps not in FPS_CHOICES:
            raise InputError(f"fps must be one of {', '.join(map(str, FPS_CHOICES))}, "
                             f"got {fps!r}")
        if not (math.isfinite(latency) and latency >= 0):
            raise InputError(f"latency must be 0 or more seconds, got {latency!r}")
        BodySlots(slots)  # checks the count
        self.device_index = device_index
        self.fps = fps
        self.rate = float(fps)
        self.slots = slots
        self.latency = float(latency)
        self.manufacturer = "Orbbec" if orbbec else "Microsoft"
        self.model = "Femto (K4A wrapper)" if orbbec else "Azure Kinect DK"
        self._wrapper = _load_wrapper(k4a_library, k4abt_library)
        with _sdk_call(f"opening {self.manufacturer} depth camera {device_index}"):
            device = self._wrapper.Device(device_index)
            try:
                self.source_id = str(device.get_serialnum())
            finally:
                device.close()
        self.name = f"azure-{self.source_id}" if name is None else name

    def _configuration(self) -> Any:
        wrapper = self._wrapper
        config = wrapper.default_configuration
        config.color_resolution = wrapper.K4A_COLOR_RESOLUTION_OFF
        config.depth_mode = wrapper.K4A_DEPTH_MODE_NFOV_UNBINNED
        config.camera_fps = getattr(wrapper, f"K4A_FRAMES_PER_SECOND_{self.fps}")
        return config

    def frames(self) -> Iterator[tuple[float, CameraFrame]]:
        """Start the device and body tracker and yield each capture's bodies.

        Yields
        ------
        ``(device_time, frame)``: the capture's device timestamp in seconds (device clock,
        centre of the depth exposure) and its :class:`~skelfuse.model.frames.CameraFrame`
        from :func:`frame_from_bodies` (``frame.time`` is the same time). Blocks until
        each body frame is ready. The tracker and device are shut down when the generator
        is closed, garbage-collected, or interrupted (KeyboardInterrupt), or when the SDK
        fails mid-stream (then :class:`InputError`).
        """
        wrapper = self._wrapper
        with _sdk_call(f"starting {self.name}"):
            device = wrapper.start_device(device_index=self.device_index,
                                          config=self._configuration())
        tracker = None
        try:
            with _sdk_call(f"starting the body tracker of {self.name}"):
                tracker = wrapper.start_body_tracker()
            slots = BodySlots(self.slots)
            while True:
                try:
                    capture = device.update()
                    body_frame = tracker.update(capture)
                    bodies = [_read_body(body_frame, i)
                              for i in range(body_frame.get_num_bodies())]
                    time = _device_time_us(body_frame, capture) / 1e6
                except SystemExit:  # the wrapper's VERIFY: it printed what failed
                    raise InputError(f"{self.name}: the SDK stopped delivering captures "
                                     "(see the SDK's message above)") from None
                frame = frame_from_bodies(bodies, slots, time)
                yield time, frame
        finally:
            if tracker is not None:
                tracker.destroy()
            device.close()
            logger.info("%s: device closed", self.name)
