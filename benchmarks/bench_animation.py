"""Bone rotations, VMC and exports: the figures of issue 15.

    python benchmarks/bench_animation.py

1. **Round trip** on every shared motion-capture clip (``../shared/data/bvh``), for the
   three sensor skeletons: joints → rotations → forward kinematics on the person's rest
   skeleton → joints; mean, 99th percentile and largest error. Then the same through a BVH
   file read back by ``bvhio`` (when installed), and over VMC (the bones' starts rebuilt
   from the local poses a receiver gets, Kinect v2).
2. **VMC per frame per person** (Kinect v2, the shipped clip): the solve (joints to Unity
   local poses), the OSC encoding, and the send to a loopback socket; bytes and datagrams
   per frame; python-osc's builders for the same bytes, for comparison.
3. **Exports**: frames per second of writing BVH, C3D and TRC.
Compile time stays out: each kernel runs once before timing.
"""

from __future__ import annotations

import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from skelfuse.animation.rest import learn_rest
from skelfuse.animation.rig import rig_for
from skelfuse.animation.rotations import forward_kinematics, matrix_from_quaternion, solve
from skelfuse.animation.vmc import VmcEncoder, continue_pose
from skelfuse.sim.retarget import load_motion

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh"


def _clips() -> list:
    clips = sorted(SHARED.glob("*/*.bvh"))
    if not clips:
        print(f"(no shared clips at {SHARED}: the shipped clip only)")
        return ["sample"]
    return clips


def round_trip() -> None:
    print("1. round trip, mm (mean / 99th percentile / max over every joint and frame)")
    for skeleton in ("kinect_v2", "kinect_v1", "azure_kinect"):
        rig = rig_for(skeleton)
        errors = []
        for clip in _clips():
            positions = load_motion(clip, skeleton).positions
            rest = learn_rest(positions, rig)
            pose = solve(positions, rig, rest.directions)
            back = forward_kinematics(positions[:, rig.skeleton.root], pose.bones, rig,
                                      rest.lengths, rest.directions)
            errors.append(np.linalg.norm(back - positions, axis=-1).ravel())
        e = 1000 * np.concatenate(errors)
        print(f"   {skeleton:13s} forward kinematics  {e.mean():5.2f} / "
              f"{np.percentile(e, 99):5.2f} / {e.max():5.2f}   ({len(_clips())} clips)")
    _bvh_round_trip()
    _vmc_round_trip()


def _bvh_round_trip() -> None:
    try:
        import bvhio
    except ImportError:
        print("   (bvhio not installed: no BVH read-back figure)")
        return
    from skelfuse.animation.bvh import write_bvh

    rig = rig_for("kinect_v2")
    starts = np.unique(rig.heads)
    errors = []
    with tempfile.TemporaryDirectory() as folder:
        for clip in _clips():
            positions = load_motion(clip).positions
            path = Path(folder) / "clip.bvh"
            write_bvh(path, positions, 30.0, rig, learn_rest(positions, rig))
            root = bvhio.readAsHierarchy(str(path))
            joints = {j.Name: j for j, _, _ in root.layout()}
            for f in range(len(positions)):
                root.loadPose(f)
                for b, name in enumerate(rig.names):
                    p = joints[name].PositionWorld
                    errors.append(np.linalg.norm(np.array([p.x, p.y, p.z])
                                                 - positions[f, rig.heads[b]]))
    e = 1000 * np.array(errors)
    print(f"   kinect_v2     BVH read by bvhio {e.mean():5.2f} / {np.percentile(e, 99):5.2f} / "
          f"{e.max():5.2f}   ({len(starts)} bone starts)")


def _vmc_round_trip() -> None:
    rig = rig_for("kinect_v2")
    encoder = VmcEncoder(rig)
    parents = rig.unity_parents
    heads = dict(zip((n for n, _, _ in rig.unity), rig.unity_heads, strict=True))
    errors = []
    for clip in _clips():
        positions = load_motion(clip).positions
        poses = encoder.poses(positions).astype(np.float32).astype(np.float64)  # as sent
        for f in range(len(positions)):
            world = {}
            for name, pose in zip(encoder.names, poses[f], strict=True):
                turn = matrix_from_quaternion(pose[3:])
                if name == "Hips":
                    world[name] = (pose[:3], turn)
                else:
                    origin, above = world[parents[name]]
                    world[name] = (origin + above @ pose[:3], above @ turn)
                joint = positions[f, heads[name]] * [1, 1, -1]
                errors.append(np.linalg.norm(world[name][0] - joint))
    e = 1000 * np.array(errors)
    print(f"   kinect_v2     VMC bones rebuilt {e.mean():6.4f} / {np.percentile(e, 99):6.4f} / "
          f"{e.max():6.4f}   (float32 as on the wire)")


def vmc_cost(frames: int = 2000) -> None:
    rig = rig_for("kinect_v2")
    clip = load_motion("sample")
    encoder = VmcEncoder(rig)
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 23)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = receiver.getsockname()
    positions = clip.positions[np.arange(frames) % len(clip.positions)]
    continue_pose(encoder.poses(positions[0]), None)  # compiled before timing
    previous, solved = None, []
    started = time.perf_counter()
    for f in range(frames):
        previous = continue_pose(encoder.poses(positions[f]), previous)
        solved.append(previous)
    solve_us = (time.perf_counter() - started) / frames * 1e6
    started = time.perf_counter()
    encoded = [encoder.encode(pose, 0.1 * f) for f, pose in enumerate(solved)]
    encode_us = (time.perf_counter() - started) / frames * 1e6
    started = time.perf_counter()
    for datagrams in encoded:
        for datagram in datagrams:
            sender.sendto(datagram, address)
    send_us = (time.perf_counter() - started) / frames * 1e6
    sizes = [sum(map(len, d)) for d in encoded]
    print("2. VMC per frame per person (Kinect v2, 19 bones)")
    print(f"   solve (joints to Unity local poses) {solve_us:6.1f} us")
    print(f"   OSC encoding                        {encode_us:6.1f} us")
    print(f"   send on loopback                    {send_us:6.1f} us")
    print(f"   encode + send                       {encode_us + send_us:6.1f} us   "
          f"(target 200 us); all three {solve_us + encode_us + send_us:.1f} us")
    print(f"   {np.mean(sizes):.0f} bytes in {len(encoded[0])} datagrams of at most "
          f"{max(max(map(len, d)) for d in encoded)} bytes")
    try:
        from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
        from pythonosc.osc_message_builder import OscMessageBuilder
    except ImportError:
        return
    started = time.perf_counter()
    for pose in solved[:500]:
        bundle = OscBundleBuilder(IMMEDIATELY)
        for name, row in zip(encoder.names, pose.tolist(), strict=True):
            message = OscMessageBuilder("/VMC/Ext/Bone/Pos")
            message.add_arg(name, "s")
            for value in row:
                message.add_arg(value, "f")
            bundle.add_content(message.build())
        bundle.build()
    print(f"   (python-osc's builders for the bones alone: "
          f"{(time.perf_counter() - started) / 500 * 1e6:.0f} us)")


def export_speed() -> None:
    from skelfuse.animation.bvh import write_bvh
    from skelfuse.animation.markers import write_c3d, write_trc

    rig = rig_for("kinect_v2")
    positions = load_motion("sample").positions
    positions = np.concatenate([positions] * 8)
    rest = learn_rest(positions, rig)
    print(f"3. exports ({len(positions):,} frames, Kinect v2)")
    with tempfile.TemporaryDirectory() as folder:
        for name, write in (
                ("BVH", lambda p: write_bvh(p, positions, 30.0, rig, rest)),
                ("C3D", lambda p: write_c3d(p, positions, 30.0, rig.skeleton.joint_names)),
                ("TRC", lambda p: write_trc(p, positions, 30.0, rig.skeleton.joint_names))):
            path = Path(folder) / f"out.{name.lower()}"
            try:
                write(path)
            except Exception as error:  # ezc3d missing: say so, go on
                print(f"   {name}: {error}")
                continue
            started = time.perf_counter()
            write(path)
            seconds = time.perf_counter() - started
            print(f"   {name} {len(positions) / seconds:10,.0f} frames/s "
                  f"({path.stat().st_size / 1e3:,.0f} kB)")


def main() -> int:
    print(f"skelfuse animation benchmark, {time.strftime('%Y-%m-%d')}, python "
          f"{sys.version.split()[0]}")
    round_trip()
    vmc_cost()
    export_speed()
    return 0


if __name__ == "__main__":
    sys.exit(main())
