"""The refactoring gate: a refactor changes no model array and no runtime velocity, bit for bit.

    # 1. the models, fitted by each tree (the LASA bench writes model_<shape>.sdsef):
    PYTHONPATH=OLD/src sdsef bench lasa --out runs/gate-old -q
    sdsef bench lasa --out runs/gate-new -q
    # 2. each tree's runtime on its own models:
    PYTHONPATH=OLD/src python benchmarks/refactor_gate.py dump runs/gate-old old.npz
    python benchmarks/refactor_gate.py dump runs/gate-new new.npz
    # 3. equal, bit for bit:
    python benchmarks/refactor_gate.py compare old.npz new.npz

``dump`` reads every ``.sdsef`` file of the folder (a pose model too) and stores its arrays
and the velocities of the numpy runtime at fixed states: 10,000 as one batch and 500 one by
one (positions in a box 1.5 times the data's; for a pose model, orientations within 150°
of the goal). ``compare`` exits 1 unless both files hold the same models with every array
and every velocity equal bit for bit (NaN equal to NaN). docs/design/benchmarks.md, "Parity gate for refactoring".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

BATCH, SINGLE = 10_000, 500


def _states(lo: np.ndarray, hi: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    middle, half = (lo + hi) / 2, (hi - lo) * 0.75
    return middle + half * rng.uniform(-1.0, 1.0, size=(count, lo.size))


def _quaternions(goal: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Unit quaternions (w, x, y, z) at most 150° from ``goal``: a random axis, a uniform angle."""
    axis = rng.normal(size=(count, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = np.radians(rng.uniform(0.0, 150.0, size=count)) / 2
    d = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], axis=1)
    w0, v0 = goal[0], goal[1:]
    w1, v1 = d[:, 0], d[:, 1:]
    w = w1 * w0 - v1 @ v0
    v = w1[:, None] * v0 + w0 * v1 + np.cross(v1, v0)
    return np.concatenate([w[:, None], v], axis=1)


def _runtime_policy(path: Path):
    """The runtime policy of any model file, in the API of whichever tree is on the path."""
    import sdsef.runtime as rt

    try:
        return rt.load(path)
    except Exception:  # trees before issue 25: a pose model loads with load_pose only
        return rt.load_pose(path)


def _velocities(path: Path, rng: np.random.Generator) -> dict[str, np.ndarray]:
    policy = _runtime_policy(path)
    if hasattr(policy, "pose_velocity"):
        header = policy.header
        lo, hi = (np.asarray(header["data"][k][:3]) for k in ("lo", "hi"))
        p = _states(lo, hi, BATCH + SINGLE, rng)
        q = _quaternions(np.asarray(policy.goal_quaternion), BATCH + SINGLE, rng)
        v, w = policy.pose_velocity(p[:BATCH], q[:BATCH])
        ones = [policy.pose_velocity(p[k], q[k]) for k in range(BATCH, BATCH + SINGLE)]
        return {
            "batch_v": v,
            "batch_w": w,
            "single_v": np.array([o[0] for o in ones]),
            "single_w": np.array([o[1] for o in ones]),
        }
    lo, hi = (np.asarray(b) for b in policy.data_box)
    x = _states(lo, hi, BATCH + SINGLE, rng)
    return {"batch": policy.velocity(x[:BATCH]), "single": np.array([policy.velocity(s) for s in x[BATCH:]])}


def dump(folder: Path, out: Path) -> None:
    try:
        from sdsef.core.modelfile import read_model_file
    except ImportError:  # trees before issue 25
        from sdsef.modelfile import read_model_file  # type: ignore[no-redef]

    stored: dict[str, np.ndarray] = {}
    models = sorted(folder.rglob("*.sdsef"))
    if not models:
        sys.exit(f"{folder}: no .sdsef files")
    for k, path in enumerate(models):
        name = str(path.relative_to(folder))
        _, arrays = read_model_file(path)
        stored.update({f"{name}/array/{key}": value for key, value in arrays.items()})
        velocities = _velocities(path, np.random.default_rng(k))
        stored.update({f"{name}/velocity/{key}": value for key, value in velocities.items()})
        print(f"{name}: {len(arrays)} arrays, {len(velocities)} velocity sets")
    np.savez(out, **stored)


def compare(a: Path, b: Path) -> int:
    with np.load(a) as fa, np.load(b) as fb:
        keys_a, keys_b = set(fa.files), set(fb.files)
        if keys_a != keys_b:
            print(
                f"different contents: only in {a}: {sorted(keys_a - keys_b)[:5]}; only in {b}: {sorted(keys_b - keys_a)[:5]}"
            )
            return 1
        differ = [
            k for k in sorted(keys_a) if not np.array_equal(fa[k], fb[k], equal_nan=True) or fa[k].dtype != fb[k].dtype
        ]
    models = {k.rsplit("/", 2)[0] for k in keys_a}  # "<model path>/array/<name>", "<model path>/velocity/<name>"
    print(f"{len(models)} models, {len(keys_a)} arrays compared: {len(differ)} differ")
    for k in differ[:20]:
        print("  differs:", k)
    return 1 if differ else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump", help="store a folder's model arrays and runtime velocities")
    d.add_argument("folder", type=Path)
    d.add_argument("out", type=Path)
    c = sub.add_parser("compare", help="exit 1 unless two dumps are equal bit for bit")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.command == "dump":
        dump(args.folder, args.out)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
