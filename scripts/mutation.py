"""Mutation testing of the geometry, nn, core components and plugin components (mutmut 3).

Usage (from the repository root, with the dev extra installed in .venv)::

    .venv/bin/python scripts/mutation.py                 # every group, one after another
    .venv/bin/python scripts/mutation.py geometry-heads  # some groups (see --list)
    .venv/bin/python scripts/mutation.py --list

Each group (``scripts/mutation/groups.toml``) names the files it mutates and the
non-parity tests it runs. The sources are copied into a private staging folder per group
(``--work``, default ``/tmp/mvskit-mutation``; never the working tree), with the two
plugins staged as top-level packages so that mutmut's module names are the imported ones,
and mutmut runs there with ``scripts/mutation/mutmut.cfg`` plus the group's settings as
its ``setup.cfg``. Per mutant, mutmut runs only the selected tests that call the mutated
function, in a child forked from a warm process, and stops it after
``(clean test time + timeout_constant) * timeout_multiplier`` seconds; ``--budget``
bounds a whole group's wall time. The score printed per file and in total is
``killed / (mutants - skipped)``, a timeout counting as killed and a mutant no test
reaches as a survivor; survivors listed in ``scripts/mutation/equivalent.toml`` (no
observable change, or one that only tensors on a CUDA device can show) are counted as
explained and left out of the second percentage, and every other survivor is printed with
its diff.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HERE = ROOT / "scripts" / "mutation"
# repository folder -> staged name, so that a plugin module's file path is its import name
PACKAGES = {
    "mvskit": "mvskit",
    "plugins/icg/mvskit_icg": "mvskit_icg",
    "plugins/baselines/mvskit_baselines": "mvskit_baselines",
}
KILLED = {"killed", "timeout", "caught by type check"}
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis", ".pytest_cache")


def staged_path(repo_path: str) -> str:
    """The path of a repository file in the staging folder."""
    for folder, name in PACKAGES.items():
        if repo_path == folder or repo_path.startswith(folder + "/"):
            return name + repo_path[len(folder) :]
    raise SystemExit(f"{repo_path}: not in a mutated package (expected one of {list(PACKAGES)})")


def load_groups() -> dict[str, dict]:
    groups = tomllib.loads((HERE / "groups.toml").read_text())
    for name, group in groups.items():
        for key in ("files", "tests"):
            if not isinstance(group.get(key), list) or not group[key]:
                raise SystemExit(f"{HERE / 'groups.toml'}: group {name!r} needs a list {key!r}")
        for f in group["files"]:
            if not (ROOT / f).is_file():
                raise SystemExit(f"{HERE / 'groups.toml'}: group {name!r}: no file {f}")
    return groups


def load_equivalent() -> dict[str, str]:
    """Mutant name -> why it changes nothing observable here: ``[equivalent]`` (nothing
    observable anywhere) and ``[needs_cuda]`` (observable only with tensors on a CUDA
    device, which the CPU-only test suite cannot have)."""
    path = HERE / "equivalent.toml"
    if not path.exists():
        return {}
    data = tomllib.loads(path.read_text())
    out = {k: str(v) for k, v in data.get("equivalent", {}).items()}
    out.update({k: f"needs CUDA: {v}" for k, v in data.get("needs_cuda", {}).items()})
    return out


def _cfg_list(key: str, values: list[str]) -> str:
    return f"{key} =\n" + "".join(f"    {v}\n" for v in values)


def stage(name: str, group: dict, work: Path, overrides: dict[str, str]) -> Path:
    """A fresh copy of the sources and tests with the group's setup.cfg."""
    folder = work / name
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    for repo_folder, staged in PACKAGES.items():
        shutil.copytree(ROOT / repo_folder, folder / staged, ignore=IGNORE)
    shutil.copytree(ROOT / "tests", folder / "tests", ignore=IGNORE)
    shutil.copy2(ROOT / "pyproject.toml", folder / "pyproject.toml")
    shutil.copy2(HERE / "mutation_profile.py", folder / "mutation_profile.py")
    if (ROOT / "registry").is_dir():
        shutil.copytree(ROOT / "registry", folder / "registry", ignore=IGNORE)
    write_config(folder, group, overrides)
    return folder


def write_config(folder: Path, group: dict, overrides: dict[str, str]) -> None:
    """The staged ``setup.cfg``: mutmut.cfg, then the overrides and the group's settings."""
    cfg = (HERE / "mutmut.cfg").read_text().rstrip("\n") + "\n"
    for key, value in overrides.items():
        cfg += f"{key} = {value}\n"
    cfg += _cfg_list("source_paths", list(PACKAGES.values()))
    cfg += _cfg_list("only_mutate", [staged_path(f) for f in group["files"]])
    cfg += _cfg_list("pytest_add_cli_args_test_selection", group["tests"])
    (folder / "setup.cfg").write_text(cfg)


def _meta_files(folder: Path, group: dict) -> list[Path]:
    return [folder / "mutants" / (staged_path(f) + ".meta") for f in group["files"]]


def keep_earlier_verdicts(folder: Path, group: dict, earlier: dict[Path, dict], rerun: set) -> None:
    """After a rerun of ``rerun`` (which makes mutmut forget every verdict, since the test
    selection changed), the earlier verdicts of the other mutants: they were killed by
    tests that are still there."""
    for meta, codes in earlier.items():
        if not meta.exists():
            continue
        data = json.loads(meta.read_text())
        for key, code in codes.items():
            if key not in rerun:
                data["exit_code_by_key"][key] = code
        tmp = meta.with_suffix(".meta.tmp")
        tmp.write_text(json.dumps(data, indent=4))
        tmp.replace(meta)


#: the test code: the tests and the checks that mvskit ships for them (the conformance
#: suite), which no group mutates
TEST_CODE = ("tests", "mvskit/testing")


def refresh_tests(folder: Path) -> None:
    """The repository's current test code in a staged folder, and its test stats dropped,
    so that mutmut maps the mutants to the new tests."""
    for base in (folder, folder / "mutants"):
        for code in TEST_CODE:
            target = base / code
            if not target.parent.is_dir():
                continue  # a staged copy without that package
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(ROOT / code, target, ignore=IGNORE)
    for target in (folder, folder / "mutants"):
        shutil.copy2(HERE / "mutation_profile.py", target / "mutation_profile.py")
    (folder / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)


def run_mutmut(
    name: str, folder: Path, names: list[str], args: argparse.Namespace, env: dict[str, str]
) -> None:
    """``mutmut run`` in ``folder`` (for ``names`` only, when given), within the budget."""
    start = time.monotonic()
    print(f"[mutation] {name}: mutmut run in {folder}", flush=True)
    cmd = [str(Path(sys.executable).with_name("mutmut")), "run", "--max-children"]
    cmd += [str(args.workers), *names]
    with (folder / "mutmut.log").open("a") as log:
        proc = subprocess.Popen(
            cmd, cwd=folder, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            rc = proc.wait(timeout=args.budget)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # mutmut and every mutant it forked
            rc = proc.wait()
            print(f"[mutation] {name}: stopped at the budget of {args.budget:.0f} s")
    took = time.monotonic() - start
    print(f"[mutation] {name}: mutmut exited {rc} after {took:.0f} s (log: {log.name})")
    with (folder / "runs.txt").open("a") as runs:
        runs.write(f"{len(names) or 'all'} mutants, exit {rc}, {took:.0f} s\n")


def statuses(folder: Path, group: dict) -> dict[str, dict[str, str]]:
    """Per repository file: mutant name -> status, from mutmut's result files."""
    from mutmut.stats import status_by_exit_code  # lazy: only after a run, from .venv

    out: dict[str, dict[str, str]] = {}
    for f in group["files"]:
        meta = folder / "mutants" / (staged_path(f) + ".meta")
        if not meta.exists():
            out[f] = {}
            continue
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        out[f] = {k: status_by_exit_code[v] for k, v in codes.items()}
    return out


def score_line(label: str, counts: Counter, equivalent: int) -> str:
    tested = sum(counts.values()) - counts["skipped"]
    killed = sum(counts[k] for k in KILLED)
    pct = 100.0 * killed / tested if tested else 0.0
    real = tested - equivalent
    pct_real = 100.0 * killed / real if real else 0.0
    return (
        f"{label:<58} {tested:>5} mutants {killed:>5} killed {pct:6.1f} %  "
        f"({equivalent} explained survivors; {pct_real:5.1f} % of the rest)"
    )


def main(argv: list[str] | None = None) -> int:
    groups = load_groups()
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("groups", nargs="*", help=f"groups to run (default: all of {list(groups)})")
    p.add_argument("--list", action="store_true", help="list the groups and exit")
    p.add_argument("--work", type=Path, default=Path("/tmp/mvskit-mutation"))
    p.add_argument("--workers", type=int, default=1, help="mutants run at once (default 1)")
    p.add_argument("--budget", type=float, default=1800.0, help="wall seconds per group")
    p.add_argument("--timeout-multiplier", type=float, help="override mutmut.cfg")
    p.add_argument("--timeout-constant", type=float, help="override mutmut.cfg (seconds)")
    p.add_argument("--report-only", action="store_true", help="summarise earlier runs only")
    p.add_argument(
        "--rerun-survivors",
        action="store_true",
        help="run an earlier run's survivors again, in its folder, with the current tests",
    )
    p.add_argument("--no-diffs", action="store_true", help="do not print survivors' diffs")
    args = p.parse_args(argv)
    if args.list:
        for name, g in groups.items():
            print(f"{name}: {', '.join(g['files'])}\n    tests: {' '.join(g['tests'])}")
        return 0
    unknown = [g for g in args.groups if g not in groups]
    if unknown:
        raise SystemExit(f"unknown group(s) {unknown}; groups are {list(groups)}")
    chosen = args.groups or list(groups)
    overrides = {}
    if args.timeout_multiplier is not None:
        overrides["timeout_multiplier"] = str(args.timeout_multiplier)
    if args.timeout_constant is not None:
        overrides["timeout_constant"] = str(args.timeout_constant)
    mutmut = Path(sys.executable).with_name("mutmut")
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "HYPOTHESIS_PROFILE": "mutation",
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    equivalent = load_equivalent()
    total: Counter = Counter()
    total_equivalent = 0
    lines: list[str] = []
    survivors: list[tuple[Path, str, str]] = []
    for name in chosen:
        group = groups[name]
        folder = args.work / name
        if not args.report_only:
            names: list[str] = []
            if args.rerun_survivors:
                names = [
                    k
                    for status in statuses(folder, group).values()
                    for k, s in status.items()
                    if s not in KILLED and s != "skipped" and k not in equivalent
                ]
                earlier = {
                    m: json.loads(m.read_text())["exit_code_by_key"]
                    for m in _meta_files(folder, group)
                    if m.exists()
                }
                refresh_tests(folder)
                write_config(folder, group, overrides)
                print(f"[mutation] {name}: {len(names)} survivors again, with the current tests")
                if names:
                    run_mutmut(name, folder, names, args, env)
                    keep_earlier_verdicts(folder, group, earlier, set(names))
            else:
                folder = stage(name, group, args.work, overrides)
                run_mutmut(name, folder, [], args, env)
        for f, status in statuses(folder, group).items():
            counts = Counter(status.values())
            eq = sum(1 for k, s in status.items() if s not in KILLED and k in equivalent)
            lines.append(score_line(f, counts, eq))
            total.update(counts)
            total_equivalent += eq
            survivors.extend(
                (folder, k, s)
                for k, s in status.items()
                if s not in KILLED and s != "skipped" and k not in equivalent
            )
    print("\n[mutation] score per file")
    for line in lines:
        print("  " + line)
    print("  " + score_line("total", total, total_equivalent))
    print(f"\n[mutation] {len(survivors)} survivors not listed as equivalent")
    for folder, key, verdict in survivors:
        print(f"  {key}: {verdict}")
        if not args.no_diffs:
            diff = subprocess.run(
                [str(mutmut), "show", key], cwd=folder, env=env, capture_output=True, text=True
            ).stdout
            body = [
                ln
                for ln in diff.splitlines()
                if ln[:1] in "+-" and not ln.startswith(("+++", "---"))
            ]
            for ln in body:
                print("      " + ln)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
