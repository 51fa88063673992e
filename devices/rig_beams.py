"""The System A part of a rig file: the ``beams`` section and the System A twins.

A System A rig file is a ``posemeter-rig`` with a ``beams`` section — the rig of
``posemeter detect spots`` / ``measure beams`` (INTERFACES.md) — and its devices::

    "beams": {"cameras": {"wall1": {"calibration": "wall1_camera.json",
                                    "plane_to_world": {"R": [[...]], "t": [x, y, z]}}, ...},
              "spots": {"1": "wall1", "2": "wall1", "3": "wall2", "4": "wall2"},
              "beams": [[ax, ay, az], [bx, by, bz]],
              "spot_start": {"1": [u, v], ...},
              "method": "optimal"},
    "devices": {"wall1": {"type": "wallcam", "source": "0", "exposure": 500, "gain": 1},
                "wall2": {...},
                "turntable": {"type": "turntable", "url": "/dev/ttyUSB1", "rate_hz": 200}}

Every camera of ``beams.cameras`` must be a device of type ``wallcam``; calibration
paths are relative to the rig file and are read into the session as
``calibrations/<camera>``.  ``"source": "sim"`` / ``"url": "sim"`` put the twins in
place of the hardware (:class:`devices.wallcam.SimWallCamera`,
:class:`devices.sim_turntable.FakeTurntable` on a pty, the driver unchanged).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from core.io.errors import InputError


def check_beams_section(b: Any, path: Path, devices: Mapping[str, Any]) -> dict[str, Path]:
    """Check the ``beams`` section of rig file ``path``; returns camera → calibration file."""
    from core.system_a.beams import check_body_beams

    sp = str(path)
    if not isinstance(b, dict):
        raise InputError("'beams' must be an object (cameras, spots, beams, spot_start)", sp)
    for k in ("cameras", "spots", "beams", "spot_start"):
        if k not in b:
            raise InputError(f"beams.{k} is missing; a System A rig needs cameras, spots, beams "
                             "and spot_start", sp)
    cams = b["cameras"]
    if not isinstance(cams, dict) or not cams:
        raise InputError("beams.cameras must name the wall cameras", sp)
    out = {}
    for name, c in cams.items():
        d = devices.get(name)
        if not isinstance(d, dict) or d.get("type") != "wallcam":
            raise InputError(f"beams.cameras.{name} needs a device {name!r} of type \"wallcam\"",
                             sp)
        if not isinstance(c, dict) or not isinstance(c.get("calibration"), str):
            raise InputError(f"beams.cameras.{name}.calibration must be a CAMERA.json path", sp)
        p = (path.parent / c["calibration"]).resolve()
        if not p.is_file():
            raise InputError(f"beams.cameras.{name}.calibration: {c['calibration']} does not "
                             "exist (paths are relative to the rig file)", sp)
        pw = c.get("plane_to_world")
        if not isinstance(pw, dict) or "R" not in pw or "t" not in pw:
            raise InputError(f"beams.cameras.{name}.plane_to_world needs R (3x3) and t (3)", sp)
        out[name] = p
    for k in ("1", "2", "3", "4"):
        if b["spots"].get(k) not in cams:
            raise InputError(f"beams.spots.{k} must name one of the cameras "
                             f"({', '.join(cams)})", sp)
        st = b["spot_start"].get(k)
        if not (isinstance(st, list) and len(st) == 2
                and all(isinstance(x, (int, float)) for x in st)):
            raise InputError(f"beams.spot_start.{k} must be [u, v] in pixels", sp)
    check_body_beams(b["beams"], sp)
    if b.get("method", "optimal") not in ("optimal", "paper"):
        raise InputError("beams.method must be \"optimal\" or \"paper\"", sp)
    return out


def start_beams_twins(rig, urls: dict[str, str], seed: int) -> None:
    """Start a :class:`FakeTurntable` for every simulated turntable of ``rig`` (its sweep is
    the scene's) and put its port in ``urls``."""
    from devices.sim_turntable import FakeTurntable

    for d in rig.cfg.devices:
        if d.sim and d.type == "turntable":
            sweep = getattr(rig.scene, "sweep", None)
            if sweep is None:
                raise InputError(f"devices.{d.name}: a simulated turntable needs "
                                 "simulation.scene = \"beams\"", rig.cfg.path)
            fake = FakeTurntable(sweep, epoch=rig.epoch, seed=seed).start()
            rig.twins.append(fake)
            urls[d.name] = fake.path


def make_trigger(rig):
    """One trigger line for the rig's simulated wall cameras; when it starts, the simulated
    sweep starts too (its hold begins), so the spots are at ``spot_start`` in the first
    frames however long the devices took to open."""
    from devices.wallcam import Trigger

    n = sum(d.sim and d.type == "wallcam" for d in rig.cfg.devices)
    if not n:
        return None
    sweep = getattr(rig.scene, "sweep", None)
    if sweep is not None:
        sweep.t0 = float("inf")        # the table holds its start attitude until the trigger

    def start_sweep(t: float) -> None:
        if sweep is not None:
            sweep.t0 = t
    return Trigger(n, [start_sweep])


def beams_rig(cfg) -> dict | None:
    """The ``beams`` section of a rig configuration (``None`` for other rigs)."""
    return cfg.raw.get("beams")


def session_kind(cfg) -> tuple[str, dict]:
    """Kind and ``config`` of the session a rig records: ``beams`` (System A: the
    ``measure beams`` rig, the method and the whole rig file, so that report and replay
    take it) or ``acquisition`` (the rig file)."""
    b = beams_rig(cfg)
    if b:
        return "beams", {"rig": b, "method": b.get("method", "optimal"), "acquisition": cfg.raw}
    return "acquisition", cfg.raw


class BeamsLive:
    """System A on the engine: the pipeline on the aligned wall-camera pairs, the
    turntable as the reference, everything into the session sink (kind ``beams``):
    ``streams/spots`` (t, frame, u, v (n, 4) px), ``results/attitude`` (t, pitch, yaw,
    roll rad, valid, frame), ``reference/attitude`` (the turntable: t, pitch, yaw, roll,
    frame) and, on the simulated rig, ``reference/attitude_truth``."""

    def __init__(self, rig, eng, sink, calibrations: Mapping[str, Mapping]):
        from devices.pipeline_beams import BeamsPipeline

        b = beams_rig(rig.cfg)
        self.sink = sink
        self.truth = getattr(rig.scene, "attitude", None) \
            if all(d.sim for d in rig.cfg.devices if d.type == "wallcam") else None
        self.pipeline = BeamsPipeline(b, calibrations, self._on_result, b.get("method", "optimal"))
        self.tables = [d.name for d in rig.devices if d.KIND == "turntable"]
        self.n_results = 0
        self.n_reference = 0
        eng.subscribe(self.pipeline, "aligned", own_thread=True)
        eng.subscribe(self._on_frames)

    def _on_result(self, r: dict) -> None:
        import numpy as np

        from core.geometry.rotation import matrix_to_euler

        self.n_results += len(r["t"])
        if self.sink is None:
            return
        self.sink.append("streams", "spots", {"t": r["t"], "frame": r["frame"], "u": r["u"],
                                              "v": r["v"]}, units={"u": "px", "v": "px"})
        self.sink.append("results", "attitude", {k: r[k] for k in ("t", "pitch", "yaw", "roll",
                                                                   "valid", "frame")})
        if self.truth is not None:
            e = matrix_to_euler(self.truth(np.asarray(r["t"])))
            self.sink.append("reference", "attitude_truth", {"t": r["t"], "pitch": e[:, 0],
                                                             "yaw": e[:, 1], "roll": e[:, 2]})

    def _on_frames(self, frames) -> None:
        import numpy as np

        if frames[0].device not in self.tables[:1]:
            return
        self.n_reference += len(frames)
        if self.sink is None:
            return
        d = np.array([f.data for f in frames])
        self.sink.append("reference", "attitude",
                         {"t": np.array([f.t_device for f in frames]), "pitch": d[:, 0],
                          "yaw": d[:, 1], "roll": d[:, 2],
                          "frame": np.array([f.counter for f in frames], np.int64)})

    def summary(self) -> dict:
        return {**dict(self.pipeline.stats), "results": self.n_results,
                "reference_samples": self.n_reference}
