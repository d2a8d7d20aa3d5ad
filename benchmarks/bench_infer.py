"""Inference memory and time at 512x640, V=5: the whole ``mvskit infer`` command against
bare forward passes, side by side.

    .venv/bin/python benchmarks/bench_infer.py --size 512x640 --views 5 --threads 1 2

Renders one synthetic scene of ``--views`` views at ``--size`` (``mvskit synth``), writes a
checkpoint of the config with seeded random weights, and then measures, each in a fresh
process with the given thread count:

- ``mvskit-infer``: the real command (``mvskit infer CKPT --data ... --out ...``) over
  every view of the scene: data loading, eval-mode forward under ``torch.inference_mode``,
  PFM/camera/image writing and previews. Peak memory is the child's peak resident set
  size (``ru_maxrss`` of the finished process); time is per view.
- ``reference-structure``: one forward pass of the same weights in the official
  implementation's op structure (``benchmarks/icg_reference.py``, ICG configs only);
- ``mvskit-forward``: one forward pass of mvskit's network (``mvskit.profiling.forward``).

Prints peak RSS, time and ratios to the reference structure run in the same run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mvskit.profiling.forward import run_isolated  # noqa: E402


def _script(name: str) -> str:
    path = Path(sys.executable).parent / name
    return str(path) if path.is_file() else name


def _checkpoint(config: str, path: Path) -> None:
    import torch

    from mvskit import CascadeMVSNet, load_config, save_network

    torch.manual_seed(0)
    save_network(CascadeMVSNet(load_config(config)), path, meta={"benchmark": "random weights"})


def _run_measured(cmd: list[str], env: dict[str, str]) -> tuple[int, str, str, int]:
    """``(exit status, stdout, stderr, peak RSS in KiB)`` of ``cmd``: the peak of that child
    alone (``os.wait4``), not the largest of every child so far as ``RUSAGE_CHILDREN`` (an
    earlier reference-structure child would otherwise stand in for a smaller infer peak).
    Linux starts a child's peak at the spawning process's own peak (about 0.65 GiB here,
    with torch imported and one network built), below every peak this measures."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, text=True, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return proc.returncode, out.read(), err.read(), usage.ru_maxrss


def _infer(ckpt: Path, data: Path, out: Path, views: int, threads: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    start = time.perf_counter()
    argv = [_script("mvskit"), "infer", str(ckpt), "--data", str(data), "--out", str(out)]
    argv += ["--num-views", str(views), "--num-workers", "0", "--no-progress"]
    code, stdout, stderr, peak_kib = _run_measured(argv, env)
    wall = time.perf_counter() - start
    if code != 0:
        raise RuntimeError(f"mvskit infer failed:\n{stderr[-4000:]}")
    views_written = next(
        int(line.split()[1]) for line in stdout.splitlines() if line.startswith("wrote ")
    )
    loop_s = float(stdout.split(" in ", 1)[1].split(" s ", 1)[0])
    return {
        "peak_mib": peak_kib / 1024,
        "wall_s": wall,
        "per_view_s": loop_s / views_written,
        "views": views_written,
        "printed": stdout.strip().splitlines()[-2:],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="512x640")
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--config", default="icg_mvsnet")
    args = parser.parse_args()
    h, w = (int(v) for v in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        data = tmp_path / "data"
        subprocess.run(
            [
                _script("mvskit"),
                "synth",
                str(data),
                "--scenes",
                "1",
                "--views",
                str(args.views),
                "--size",
                f"{h}x{w}",
                "--lights",
                "1",
                "--quiet",
            ],
            check=True,
            capture_output=True,
        )
        ckpt = tmp_path / "model.ckpt"
        _checkpoint(args.config, ckpt)
        for threads in args.threads:
            infer = _infer(ckpt, data / "mvs", tmp_path / f"out{threads}", args.views, threads)
            rows = []
            forward = {
                "threads": threads,
                "size": (h, w),
                "views": args.views,
                "batch": 1,
                "warmup": 1,
                "repeats": 1,
            }
            if args.config.startswith("icg"):
                rows.append(
                    run_isolated(
                        {
                            "label": "reference-structure",
                            **forward,
                            "builder": "benchmarks.icg_reference:build_reference",
                            "builder_args": {"config": args.config},
                            "pythonpath": [str(Path(__file__).resolve().parents[1])],
                        }
                    )
                )
            rows.append(run_isolated({"label": "mvskit-forward", **forward, "config": args.config}))
            base = rows[0]
            print(f"\n{args.config} inference, {h}x{w}, V={args.views}, {threads} thread(s)")
            print(f"{'row':<20} {'peak RSS MiB':>12} {'s/view':>8} {'peak/ref':>9} {'time/ref':>9}")
            for r in rows:
                print(
                    f"{r.label:<20} {r.peak_rss_mib:>12.0f} {r.median_s:>8.2f} "
                    f"{r.peak_rss_mib / base.peak_rss_mib:>9.2f} "
                    f"{r.median_s / base.median_s:>9.2f}"
                )
            print(
                f"{'mvskit-infer':<20} {infer['peak_mib']:>12.0f} {infer['per_view_s']:>8.2f} "
                f"{infer['peak_mib'] / base.peak_rss_mib:>9.2f} "
                f"{infer['per_view_s'] / base.median_s:>9.2f}"
            )
            print(
                f"  ({infer['views']} views; the command printed: {' / '.join(infer['printed'])})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
