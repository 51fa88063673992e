"""Rig configuration: one JSON or TOML file naming the devices, transports and calibrations.

Format (``docs/devices.md`` has the full description; TOML has the same keys)::

    {"kind": "posemeter-rig", "name": "...",
     "simulation": {"scene": "core", "seed": 0, "start_s": 30, "process": false},
     "calibrations": {"linecams": "linecam_rig.json", "area_camera": "camera.json",
                   "target": "target.json",                # paths relative to this file
                   "survey_to_camera": "survey_to_camera.json"},   # optional
     "engine": {"buffer_frames": 8192, "sync": ["1L", ...], "nearest": ["tilt", "area"],
                "align_window_s": 1.0, "nearest_tol_s": 0.1, "read_timeout": 0.05},
     "devices": {"<name>": {"type": "linecam" | "tilt" | "areacam" | "replay", ...}}}

Every other key of a device is a parameter of its driver (``LineBoard``,
``TiltSensor``, ``AreaCamera``, ``ReplayCamera``), validated with its unit and
range.  ``"url": "sim"`` (boards, tilt sensor) or ``"source": "sim"`` (area
camera) replaces the hardware by its simulated twin — the real driver then talks
to the twin over a loopback socket or a pseudo-terminal.  With no file,
:data:`DEFAULT_RIG` (``resources/rig_simulated.json``) is used.
"""

from __future__ import annotations

import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.io.errors import InputError
from core.io.fileio import read_json
from devices.areacam import AreaCamera, ReplayCamera, SimAreaCamera
from devices.base import Device
from devices.linecam_board import LineBoard
from devices.tiltsensor import TiltSensor
from devices.turntable import Turntable


def _resources() -> Path:
    """``resources/`` beside the packages: in the source tree, in site-packages (package
    data of the wheel, pyproject) and in the PyInstaller bundle (``_internal/``) alike."""
    return Path(__file__).resolve().parent.parent / "resources"


RESOURCES = _resources()
DEFAULT_RIG = RESOURCES / "rig_simulated.json"
DRIVERS = {"linecam": LineBoard, "tilt": TiltSensor, "areacam": AreaCamera,
           "replay": ReplayCamera, "wallcam": AreaCamera, "turntable": Turntable}
SYSTEM_A_RIG = RESOURCES / "rig_system_a.json"
ENGINE_KEYS = {"buffer_frames": int, "sync": list, "nearest": list, "align_window_s": float,
               "nearest_tol_s": float, "read_timeout": float, "retry_min_s": float,
               "retry_max_s": float, "stop_timeout": float}


@dataclass
class DeviceSpec:
    name: str
    type: str
    params: dict[str, Any]
    sim: bool


@dataclass
class RigConfig:
    path: str
    name: str
    devices: list[DeviceSpec]
    engine: dict[str, Any]
    calibrations: dict[str, Path]
    simulation: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict)


def _load_any(path: Path) -> dict:
    sp = str(path)
    if path.suffix.lower() == ".toml":
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError("file not found; give the path of a rig configuration "
                             "(.json or .toml)", sp) from None
        except OSError as exc:
            raise InputError(f"cannot read file ({exc.strerror})", sp) from None
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"invalid TOML ({exc})", sp) from None
    return read_json(path)


def load_rig(path: str | Path | None = None) -> RigConfig:
    """Read and check a rig file (``None``: the simulated rig in ``resources/``)."""
    path = Path(path) if path is not None else DEFAULT_RIG
    sp = str(path)
    obj = _load_any(path)
    if obj.get("kind") != "posemeter-rig":
        raise InputError(f"'kind' must be \"posemeter-rig\", got {obj.get('kind')!r}", sp)
    devs = obj.get("devices")
    if not isinstance(devs, dict) or not devs:
        raise InputError("'devices' must be an object naming at least one device", sp)
    specs = []
    for name, d in devs.items():
        if not isinstance(d, dict):
            raise InputError(f"devices.{name} must be an object with a 'type'", sp)
        typ = d.get("type")
        if typ not in DRIVERS:
            raise InputError(f"devices.{name}.type = {typ!r}; one of {', '.join(DRIVERS)}", sp)
        params = {k: v for k, v in d.items() if k != "type"}
        sim = params.get("url") == "sim" or params.get("source") == "sim"
        try:
            if sim and typ == "areacam":
                SimAreaCamera(name, **{k: v for k, v in params.items() if k != "source"})
            elif sim and typ == "wallcam":
                from devices.params import Params
                from devices.wallcam import SimWallCamera
                Params(SimWallCamera.PARAMS, {k: v for k, v in params.items() if k != "source"},
                       where=name)
            elif sim:
                DRIVERS[typ](name, **{k: v for k, v in params.items() if k != "url"})
            else:
                DRIVERS[typ](name, **params)
        except InputError as exc:
            raise InputError(f"devices.{exc.message}", sp) from None
        specs.append(DeviceSpec(name, typ, params, sim))
    engine = obj.get("engine", {})
    if not isinstance(engine, dict):
        raise InputError("'engine' must be an object", sp)
    for k, v in engine.items():
        kind = ENGINE_KEYS.get(k)
        if kind is None:
            raise InputError(f"engine.{k} is not known; known: {', '.join(ENGINE_KEYS)}", sp)
        if kind is list:
            if not isinstance(v, list) or any(x not in devs for x in v):
                raise InputError(f"engine.{k} must list device names among {', '.join(devs)}", sp)
        elif isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0:
            raise InputError(f"engine.{k} must be a positive number, got {v!r}", sp)
    cals = {}
    for k, v in (obj.get("calibrations") or {}).items():
        if v is None:
            continue
        if not isinstance(v, str):
            raise InputError(f"calibrations.{k} must be a file path", sp)
        p = (path.parent / v).resolve()
        if not p.is_file():
            raise InputError(f"calibrations.{k}: {v} does not exist (paths are relative to "
                             "the rig file)", sp)
        cals[k] = p
    sim = obj.get("simulation") or {}
    if not isinstance(sim, dict):
        raise InputError("'simulation' must be an object", sp)
    if sim.get("scene", "simple") not in ("core", "simple", "beams"):
        raise InputError(f"simulation.scene = {sim.get('scene')!r}; \"core\" (the core's "
                         "System B simulator), \"beams\" (System A) or \"simple\" is needed",
                         sp)
    if "beams" in obj:
        from devices.rig_beams import check_beams_section
        cals.update(check_beams_section(obj["beams"], path, devs))
    for k in ("seed", "start_s", "hold_s"):
        v = sim.get(k, 0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise InputError(f"simulation.{k} must be a number >= 0, got {v!r}", sp)
    return RigConfig(sp, str(obj.get("name", path.stem)), specs, dict(engine), cals, dict(sim), obj)


class Rig:
    """Devices built from a :class:`RigConfig`, with their simulated twins running.

    Use as a context manager; ``engine()`` makes the acquisition engine.
    """

    def __init__(self, cfg: RigConfig, scene=None, epoch: float | None = None):
        self.cfg = cfg
        self.epoch = time.time() if epoch is None else epoch
        # a scene object given by the caller lives in this process: the twins must too
        self.in_process = scene is not None or not cfg.simulation.get("process", False)
        if scene is None:
            from devices.scene_core import make_scene
            sim = cfg.simulation
            extra = {"hold_s": float(sim.get("hold_s", 0.0))} if sim.get("scene") == "beams" \
                else {}
            scene = make_scene(sim.get("scene", "simple"), seed=int(sim.get("seed", 0)),
                               t0=self.epoch - float(sim.get("start_s", 0.0)), **extra)
        self.scene = scene
        self.twins: list = []
        self.devices: list[Device] = []
        self._server = None
        #: the devices the sim server process serves (its death takes them all)
        self.server_devices: list[str] = []
        self._link_dir: str | None = None

    def __enter__(self) -> "Rig":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> "Rig":
        from devices.sim_board import FakeLineBoard
        from devices.sim_tilt import FakeInclinometer

        seed = int(self.cfg.simulation.get("seed", 0))
        sim_boards = [d for d in self.cfg.devices if d.sim and d.type == "linecam"]
        sim_tilts = [d for d in self.cfg.devices if d.sim and d.type == "tilt"]
        urls: dict[str, str] = {}
        if sim_tilts and self._link_dir is None:
            # the simulated tilt port as a stable link (as /dev/serial/by-id): a twin that
            # unplugs, or a sim server started again, comes back under the same name
            import tempfile
            self._link_dir = tempfile.mkdtemp(prefix="posemeter-sim-ports-")
        if not self.in_process and (sim_boards or sim_tilts):
            from devices.sim_server import spawn
            rates = {float(d.params.get("line_rate_hz", 2000.0)) for d in sim_boards} or {2000.0}
            modes = {d.params.get("mode", "raw") for d in sim_boards} or {"raw"}
            if len(rates) > 1 or len(modes) > 1 or len(sim_tilts) > 1:
                raise InputError("simulation.process runs simulated boards of one line rate "
                                 "and mode and one tilt sensor; set \"process\": false",
                                 self.cfg.path)
            sim = self.cfg.simulation
            self._server = spawn([f"{d.name}:{int(d.params.get('camera_id', 0))}"
                                  for d in sim_boards], rate=rates.pop(),
                                 mode=modes.pop(),
                                 tilt=sim_tilts[0].params.get("protocol", "bin68") if sim_tilts else "",
                                 seed=seed, epoch=self.epoch, scene=sim.get("scene", "simple"),
                                 start_s=float(sim.get("start_s", 0.0)),
                                 link_dir=self._link_dir,
                                 tilt_name=sim_tilts[0].name if sim_tilts else "tilt")
            urls.update(self._server.info["boards"])
            if sim_tilts:
                urls[sim_tilts[0].name] = self._server.info["tilt"]
            self.server_devices = [d.name for d in sim_boards] + [d.name for d in sim_tilts[:1]]
        else:
            for d in sim_boards:
                cam = d.name if d.name in self.scene.linecams else "1L"
                fb = FakeLineBoard(int(d.params.get("camera_id", 0)), cam, self.scene,
                                   epoch=self.epoch, seed=seed,
                                   line_rate_hz=float(d.params.get("line_rate_hz", 2000.0)),
                                   mode=d.params.get("mode", "raw")).start()
                self.twins.append(fb)
                urls[d.name] = fb.url
            for d in sim_tilts:
                ft = FakeInclinometer(d.params.get("protocol", "bin68"),
                                      int(d.params.get("address", 0)), self.scene,
                                      seed=seed, link_dir=self._link_dir,
                                      stream_hz=0.0 if float(d.params.get("poll_hz", 20)) > 0 else 20.0
                                      ).start()
                self.twins.append(ft)
                urls[d.name] = ft.path
        from devices.rig_beams import make_trigger, start_beams_twins
        start_beams_twins(self, urls, seed)
        trigger = make_trigger(self)
        for d in self.cfg.devices:
            params = dict(d.params)
            if d.sim and d.type == "wallcam":
                from devices.wallcam import SimWallCamera
                params.pop("source")
                self.devices.append(SimWallCamera(d.name, scene=self.scene, epoch=self.epoch,
                                                  trigger=trigger, **params))
                continue
            if d.sim and d.type == "turntable":
                params["url"] = urls[d.name]
                params.setdefault("clock_sync", False)   # the twin's clock is the host's
                self.devices.append(Turntable(d.name, **params))
                continue
            if d.sim and d.type == "areacam":
                params.pop("source")
                self.devices.append(SimAreaCamera(d.name, scene=self.scene, epoch=self.epoch,
                                                  **params))
                continue
            if d.sim:
                params["url"] = urls[d.name]
                if d.type == "linecam":
                    # a simulated board's clock is the host's (as a PTP-synchronised board's):
                    # its time stamps need no mapping unless the rig file asks for it
                    params.setdefault("clock_sync", False)
            self.devices.append(DRIVERS[d.type](d.name, **params))
        return self

    def stop(self) -> None:
        for d in self.devices:
            if hasattr(d, "release"):          # shared-memory frame rings
                d.release()
        for t in self.twins:
            t.stop()
        self.twins = []
        if self._server is not None:
            self._server.close()
            self._server = None
        if self._link_dir is not None:
            import shutil
            shutil.rmtree(self._link_dir, ignore_errors=True)
            self._link_dir = None

    # ------------------------------------------------------------------ twin supervision
    def twin_faults(self) -> dict[str, str]:
        """Simulated devices whose twin is gone, with why: every device of a sim server
        process that ended (killed, crashed)."""
        srv = self._server
        why = srv.ended() if srv is not None else None
        return {n: why for n in self.server_devices} if why else {}

    def restart_twins(self) -> list[str]:
        """Start a sim server process that ended again, on the same ports and tilt link
        (the simulated hardware switched back on); the drivers' URLs follow if an
        endpoint moved.  Returns the names of the devices it serves ([] if it ran)."""
        srv = self._server
        if srv is None or srv.alive():
            return []
        srv.respawn()
        new = dict(srv.info["boards"])
        tilts = [d.name for d in self.cfg.devices if d.sim and d.type == "tilt"]
        if tilts and srv.info.get("tilt"):
            new[tilts[0]] = srv.info["tilt"]
        for d in self.devices:
            if d.name in new and d.params["url"] != new[d.name]:
                d.params.update({"url": new[d.name]})
        return list(self.server_devices)

    def engine(self, **overrides):
        from devices.engine import Engine
        kw = dict(self.cfg.engine)
        kw.update(overrides)
        return Engine(self.devices, **kw)

    def linecam_rig(self):
        """The line-camera rig for the far pipeline: the ``linecams`` calibration when
        given, else the simulated scene's own (perfect) rig; ``None`` if neither."""
        if "linecams" in self.cfg.calibrations:
            from core.far.linecam import rig_from_dict
            p = self.cfg.calibrations["linecams"]
            return rig_from_dict(read_json(p), str(p))
        if all(d.sim for d in self.cfg.devices if d.type == "linecam"):
            return getattr(self.scene, "rig", None)
        return None

    def area_camera_model(self):
        """The area camera's model for the near pipeline: the ``area_camera`` calibration
        (a pinhole CAMERA.json) when given, else the simulated scene's camera."""
        if "area_camera" in self.cfg.calibrations:
            from core.geometry.camera import load_camera
            return load_camera(self.cfg.calibrations["area_camera"])
        if all(d.sim for d in self.cfg.devices if d.type == "areacam"):
            return getattr(self.scene, "camera", None)
        return None

    def near_target(self):
        """The inner LED ring: the ``target`` calibration (TARGET.json with its explicit
        ``"ids"``, in the order the ring identification names the LEDs) when given, else
        the 280 mm ring of seed 001."""
        from core.near.pnp import ring_target
        if "target" in self.cfg.calibrations:
            from core.near.pnp import load_target
            return load_target(self.cfg.calibrations["target"], order="ids")
        return ring_target(280.0, ("I1", "I2", "I3", "I4"))

    def survey_to_camera(self):
        """The far segment's survey frame → area camera transform
        (:class:`core.segmented.frames.SurveyToCamera`): the ``survey_to_camera``
        calibration when given, else None (the rig's survey frame is the camera's, as
        in the simulated scene)."""
        if "survey_to_camera" in self.cfg.calibrations:
            from core.segmented.frames import load_survey_to_camera
            return load_survey_to_camera(self.cfg.calibrations["survey_to_camera"])
        return None

    def calibration_records(self) -> dict[str, dict]:
        """Every calibration the pipelines use, as full records: the configured files,
        and on a simulated rig the scene's own models (so a session is traceable)."""
        recs = {k: read_json(p) for k, p in self.cfg.calibrations.items()}
        src = {"source": "the simulated scene's model (no calibration file configured)"}
        if "linecams" not in recs:
            lr = self.linecam_rig()
            if lr is not None and hasattr(lr, "as_dict"):
                recs["linecams"] = {**lr.as_dict(), **src}
        if "area_camera" not in recs:
            cam = self.area_camera_model()
            if cam is not None and hasattr(cam, "as_json"):
                recs["area_camera"] = {**cam.as_json(), **src}
        return recs
