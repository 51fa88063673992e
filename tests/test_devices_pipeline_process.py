"""The near pipeline in a process of its own (devices/pipeline_process.py): the same
results as in the acquisition's interpreter, frames overwritten in the ring counted and
never solved from torn pixels, a dead child reported, a closed parent ending the child."""

from __future__ import annotations

import time

import numpy as np
import pytest

from core.near.pnp import ring_target
from devices.pipeline import NearPipeline
from devices.pipeline_process import PipelineProcess
from devices.rigconfig import Rig, load_rig
from devices.scene_core import CoreScene

FACTORY = "devices.pipeline:NearPipeline"


@pytest.fixture(scope="module")
def near():
    """40 area-camera frames of the simulated rig at ~1.5 m (inner ring lit), copied out
    of the camera's buffers; the camera model and the target."""
    epoch = time.time()
    frames = []
    with Rig(load_rig(), scene=CoreScene(t0=epoch - 75.0), epoch=epoch) as rig:
        model = rig.area_camera_model()
        eng = rig.engine()
        eng.subscribe(lambda fs: frames.extend(f._replace(data=np.array(f.data))
                                               for f in fs if f.kind == "image"))
        eng.start()
        end = time.monotonic() + 20.0
        while len(frames) < 40 and time.monotonic() < end:
            time.sleep(0.05)
        eng.stop()
    assert len(frames) >= 40
    return frames[:40], model, ring_target(280.0)


def _joined(results):
    return {k: np.concatenate([r[k] for r in results]) for k in results[0]}


def _in_process(frames, model, target):
    npl = NearPipeline(model, target)
    out = [r for r in (npl.process([f]) for f in frames) if r is not None]
    return _joined(out), npl


def test_results_are_those_of_the_pipeline_in_this_process(near):
    frames, model, target = near
    ref, npl = _in_process(frames, model, target)
    got, health = [], []
    p = PipelineProcess(FACTORY, (model, target), name="near", on_result=got.append,
                        on_health=health.append)
    for f in frames:
        p([f])
    assert p.close(10.0)
    res = _joined(got)
    assert np.array_equal(res["frame"], ref["frame"]) and len(res["frame"]) == 40
    for k in ("X", "Y", "Z", "pitch", "yaw", "roll", "rms_px"):
        assert np.allclose(res[k], ref[k], rtol=0, atol=1e-9), k
    assert np.array_equal(res["status"], ref["status"])
    # every frame delivered, counted as the pipeline counts them; its health came along
    assert p.stats["pipeline.solved"] == npl.stats["solved"] == 40
    assert p.stats["batches"] == 40 and p.stats.get("dropped_items", 0) == 0
    assert health and health[-1] == npl.health()
    assert p.fault is None and p.popen.poll() is not None      # the child has ended


def test_frames_written_over_in_the_ring_are_counted_lost_never_solved(near):
    frames, model, target = near
    ref, _ = _in_process(frames, model, target)
    by_frame = {int(f): i for i, f in enumerate(ref["frame"])}
    got = []
    p = PipelineProcess(FACTORY, (model, target), name="near", on_result=got.append, slots=2)
    for f in frames:                     # 40 frames into 2 slots, as fast as they go
        p([f])
    assert p.close(10.0)
    lost = p.stats.get("dropped_items", 0)
    res = _joined(got) if got else {"frame": np.array([], int)}
    assert len(res["frame"]) + lost == 40 and lost > 0
    # what was solved was solved from the frame's own pixels
    for j, fr in enumerate(res["frame"]):
        i = by_frame[int(fr)]
        assert abs(res["Z"][j] - ref["Z"][i]) < 1e-9 and abs(res["roll"][j] - ref["roll"][i]) < 1e-12


def test_a_new_image_size_gets_a_new_ring(near):
    frames, model, target = near
    got = []
    p = PipelineProcess(FACTORY, (model, target), name="near", on_result=got.append)
    # sizes changing faster than the child attaches the rings: each ring's name must stay
    # until the child has mapped it (a race the full suite once lost)
    for j in range(4):
        p(frames[6 * j:6 * j + 3])
        p([f._replace(data=f.data[:360, :640].copy())      # LEDs cut off: no ring, counted
           for f in frames[6 * j + 3:6 * j + 6]])
    assert p.close(10.0)
    assert p.stats["pipeline.frames"] == 24 and p.stats.get("errors", 0) == 0
    assert p.stats.get("dropped_items", 0) == 0
    assert len(_joined(got)["frame"]) == 24 - p.stats["pipeline.no_ring"] >= 12


def test_a_dead_child_is_reported_and_its_frames_counted(near):
    frames, model, target = near
    faults = []
    p = PipelineProcess(FACTORY, (model, target), name="near", on_fault=faults.append)
    p.popen.kill()
    p.popen.wait()
    end = time.monotonic() + 5.0
    while p.fault is None and time.monotonic() < end:
        p(frames[:1])
        time.sleep(0.05)
    assert p.fault is not None and "near process ended" in p.fault
    assert faults == [p.fault]                       # said once, to the acquisition
    n = p.stats["dropped_items"]
    p(frames[:2])
    assert p.stats["dropped_items"] == n + 2
    t = time.monotonic()
    assert not p.close(5.0)
    assert time.monotonic() - t < 2.0


def test_the_child_ends_when_its_parent_is_killed():
    import signal
    import subprocess
    import sys

    from core.io.child import proc_stat, project_env
    code = ("import time; from core.near.sim import near_camera; "
            "from core.near.pnp import ring_target; "
            "from devices.pipeline_process import PipelineProcess; "
            "p = PipelineProcess('devices.pipeline:NearPipeline', "
            "(near_camera(), ring_target(280.0)), name='near'); "
            "print(p.popen.pid, flush=True); time.sleep(120)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              env=project_env())
    try:
        child = int(parent.stdout.readline())
        assert proc_stat(str(child)) is not None
        parent.send_signal(signal.SIGKILL)
        parent.wait(10.0)
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            st = proc_stat(str(child))
            if st is None or st[0] == "Z":       # gone (or a zombie of a reaper-less init)
                break
            time.sleep(0.05)
        st = proc_stat(str(child))
        assert st is None or st[0] == "Z"
    finally:
        parent.kill()
        parent.wait()


def test_a_pipeline_that_cannot_be_built_is_refused_with_its_reason():
    with pytest.raises(RuntimeError, match="could not start its pipeline: AttributeError"):
        PipelineProcess("devices.pipeline:NoSuchPipeline", (), name="near")


def test_a_spare_child_is_taken_and_the_next_one_started_when_it_closes(near):
    # its interpreter start-up (≈ 0.3 s of CPU) happens before Start, and the next one's
    # at Stop: neither at Start, when the window paints its first data
    import devices.pipeline_process as pp
    frames, model, target = near
    ref, _ = _in_process(frames[:10], model, target)
    pp.prespawn(FACTORY)
    first = pp._spares[(FACTORY, 0)][0]
    got = []
    p = PipelineProcess(FACTORY, (model, target), name="near", on_result=got.append,
                        spare=True)
    assert p.from_spare and p.popen.pid == first.pid and (FACTORY, 0) not in pp._spares
    for f in frames[:10]:
        p([f])
    assert p.close(10.0)
    res = _joined(got)
    assert np.array_equal(res["frame"], ref["frame"])
    assert np.allclose(res["X"], ref["X"], rtol=0, atol=1e-9, equal_nan=True)
    nxt = pp._spares[(FACTORY, 0)][0]
    assert nxt.pid != first.pid and nxt.poll() is None      # the next Start's, waiting
    # a spare that cannot build its pipeline says why, as a new child does
    with pytest.raises(RuntimeError, match="could not start its pipeline"):
        PipelineProcess(FACTORY, (model, target), {"no_such_option": 1}, name="near",
                        spare=True)
    assert nxt.wait(10) != 0                       # it took the spare, which then ended
    pp.prespawn(FACTORY)
    idle = pp._spares[(FACTORY, 0)][0]
    pp.discard_spares()                            # an unused spare ends cleanly
    assert idle.wait(10) == 0 and not pp._spares
