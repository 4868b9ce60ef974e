"""Planner benchmarks: batch IK and plan building, as ratios measured in one run.

    python benchmarks/bench_planner.py [--repeat N]

1. All eight IK branches over the seed's 1000-pose line A=>B:
   - batch (``planner.ik_branches`` on the whole line at once),
   - the same solver called pose by pose in a Python loop,
   - PyBullet's numeric ``calculateInverseKinematics`` on the twin's URDF of
     the same arm (one branch only), with its accuracy; with PyBullet's
     default damping the error is centimetres, so small ``jointDamping`` is
     used and reported too.
   Target: at least 300,000 poses per second for all branches.
2. Building and sampling the whole default plan (two blocks) at 10 ms.
   Target: under 30 ms.

Each time is the best of ``--repeat`` runs (the least disturbed by the rest of a shared machine).

Nothing here is asserted; ``benchmarks/run_all.py`` writes the figures into docs/performance.md.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from planner import DEFAULT_ARM, build_plan, fk, ik_branches, solve_near
from planner.kinematics import pose_to_matrix

from figures import Figure, add_json_flag, finish

CUP_DOWN = [np.pi, 0.0, -np.pi / 2]


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def line_poses(n=1000):
    return np.array([[x, 0.35, 0.20, *CUP_DOWN] for x in np.linspace(0.15, -0.15, n)])


def pybullet_ik(poses, q_seed, damping, warm=True):
    import pybullet as p

    from twin.profile import load_profile
    from twin.urdf import CUP_LINK, arm_urdf

    cid = p.connect(p.DIRECT)
    fd, path = tempfile.mkstemp(suffix=".urdf")
    with os.fdopen(fd, "w") as f:
        f.write(arm_urdf(DEFAULT_ARM, load_profile("nominal")))
    body = p.loadURDF(path, useFixedBase=True, physicsClientId=cid)
    os.unlink(path)
    for j in range(6):
        p.resetJointState(body, j, q_seed[j], physicsClientId=cid)
    out = np.empty((len(poses), 6))
    Ts = pose_to_matrix(poses)
    t = time.perf_counter()
    for i, Tm in enumerate(Ts):
        R = Tm[:3, :3]
        # rotation matrix -> quaternion (x, y, z, w)
        w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
        x = np.copysign(np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
        y = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
        z = np.copysign(np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
        kw = {"jointDamping": [damping] * 6} if damping is not None else {}
        q = p.calculateInverseKinematics(body, CUP_LINK, Tm[:3, 3].tolist(), [x, y, z, w],
                                         maxNumIterations=100, residualThreshold=1e-9, physicsClientId=cid, **kw)
        out[i] = q[:6]
        start = out[i] if warm else q_seed  # warm: from the previous answer; cold: from the line's start
        for j in range(6):
            p.resetJointState(body, j, start[j], physicsClientId=cid)
    elapsed = time.perf_counter() - t
    p.disconnect(physicsClientId=cid)
    err = np.linalg.norm(fk(out)[:, :3, 3] - Ts[:, :3, 3], axis=1)
    return elapsed, err


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=20, help="timing repeats; the best is reported")
    add_json_flag(ap)
    args = ap.parse_args(argv)

    poses = line_poses()
    n = len(poses)
    ik_branches(poses)  # warm-up
    t_batch = best_of(lambda: ik_branches(poses), args.repeat)
    t_loop = best_of(lambda: [ik_branches(pz) for pz in poses], max(1, args.repeat // 2))
    q_seed = solve_near(poses[0], np.zeros(6))
    figures = [Figure("batch IK, all 8 branches", n / t_batch, "poses/s", ">= 300000", ratio=False,
                      note=f"{n} poses of the line A=>B, best of {args.repeat}"),
               Figure("batch IK against a per-pose loop of the same solver", t_loop / t_batch, "x")]
    print(f"IK, all 8 branches, {n} poses of the line A=>B")
    print(f"  batch           {t_batch * 1e3:8.2f} ms  {n / t_batch:12,.0f} poses/s  (target >= 300,000)")
    print(f"  per-pose loop   {t_loop * 1e3:8.2f} ms  {n / t_loop:12,.0f} poses/s  batch is {t_loop / t_batch:.1f}x faster")
    for damping, warm, label in ((None, True, "default damping, warm"), (None, False, "default damping, cold"),
                                 (1e-4, True, "damping 1e-4, warm"), (1e-4, False, "damping 1e-4, cold")):
        try:
            t_pb, err = pybullet_ik(poses, q_seed, damping, warm)
        except ImportError as e:
            print(f"  pybullet IK     skipped ({e})")
            break
        if label == "default damping, warm":
            figures.append(Figure("batch IK (8 branches) against PyBullet's numeric IK (1 branch)", t_pb / t_batch,
                                  "x", note="calculateInverseKinematics, default damping, warm start"))
        print(f"  pybullet {label:<22} {t_pb * 1e3:8.2f} ms  {n / t_pb:12,.0f} poses/s (1 branch)  "
              f"batch is {t_pb / t_batch:.1f}x faster; position error median {np.median(err) * 1e6:.2f} um, "
              f"max {err.max() * 1e6:.2f} um")
    T = fk(np.array([solve_near(pz, q_seed) for pz in poses[:5]]))
    print(f"  analytic IK position error on the line: {np.abs(T[:, :3, 3] - poses[:5, :3]).max():.1e} m")

    build_plan()  # warm-up
    t_plan = best_of(lambda: build_plan().sample(0.01), args.repeat)
    print(f"\nDefault plan (2 blocks), build + sample at 10 ms: {t_plan * 1e3:.1f} ms (target < 30 ms)")
    figures.append(Figure("default plan (2 blocks), build + sample at 10 ms", t_plan * 1e3, "ms", "< 30",
                          ratio=False, note=f"best of {args.repeat}"))
    t_build = best_of(lambda: build_plan(check=False), args.repeat)
    print(f"  of which building without the limit check: {t_build * 1e3:.1f} ms "
          f"({t_build / t_plan:.0%} of the total)")
    return finish(args, figures)


if __name__ == "__main__":
    main()
