"""DTU evaluation parity: the official Python evaluation's numbers on ``dtu_eval_case.npz``.

The fixture (``fusion_eval`` layout) holds a predicted and a ground-truth cloud, the
thinning order the official run used (``shuffle_perm``) and the points it kept, and the
official accuracy, completeness, overall and counts for every variant ``<v>_acc`` (an
all-true observation mask, a real mask and plane, ...), plus the same under other seeded
orders (``<v>_shuffle_seed_results``). Everything is read from the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mvskit.evaluation.dtu import ObsMask, dtu_eval
from mvskit.evaluation.files import evaluate_dtu_file
from mvskit.evaluation.thinning import thin_points
from mvskit.io.ply import write_ply
from tests.parity.conftest import fixture_case

TOL = 1e-4  # mm


@pytest.fixture(scope="module")
def case() -> dict[str, Any]:
    return fixture_case("fusion_eval", "dtu_eval_case.npz")


def _variants(case: dict[str, Any]) -> list[str]:
    return sorted(k.removesuffix("_acc") for k in case if k.endswith("_acc"))


def _obs_mask(case: dict[str, Any], v: str) -> ObsMask:
    if f"{v}_ObsMask" in case:
        mask = case[f"{v}_ObsMask"].astype(bool)
    else:
        mask = np.ones(tuple(int(s) for s in case[f"{v}_ObsMask_shape"]), dtype=bool)
    return ObsMask(mask, case[f"{v}_BB"], float(case[f"{v}_Res"]))


def _options(case: dict[str, Any]) -> dict[str, float]:
    return {
        "downsample": float(case["downsample_density"]),
        "max_dist": float(case["max_dist"]),
        "patch": float(case["patch_size"]),
    }


def test_thinning_keeps_the_official_points(case: dict[str, Any]) -> None:
    keep = thin_points(case["pred"], float(case["downsample_density"]), order=case["shuffle_perm"])
    assert np.array_equal(keep, case["down_keep_sorted_idx"])


def test_scores_and_counts_match(case: dict[str, Any]) -> None:
    variants = _variants(case)
    assert variants
    for v in variants:
        r = dtu_eval(
            case["pred"],
            case["gt"],
            obs_mask=_obs_mask(case, v),
            plane=case[f"{v}_P"],
            order=case["shuffle_perm"],
            **_options(case),
        )
        for key, name in (("accuracy", "acc"), ("completeness", "comp"), ("overall", "overall")):
            assert abs(getattr(r, key) - float(case[f"{v}_{name}"])) <= TOL, (v, key)
        expected = {
            "thinned": "n_down",
            "inbound": "n_data_in_bb_patch",
            "in_mask": "n_acc_in_mask",
            "acc_used": "n_acc_used",
            "gt_above": "n_stl_above",
            "comp_used": "n_comp_used",
        }
        for mine, theirs in expected.items():
            if f"{v}_{theirs}" in case:
                assert r.counts[mine] == int(case[f"{v}_{theirs}"]), (v, mine)


def test_other_thinning_orders_match(case: dict[str, Any]) -> None:
    """Row ``s`` of ``<v>_shuffle_seed_results`` is the evaluation with the order
    ``numpy.random.default_rng(s).permutation(N)`` (row 0 is ``shuffle_perm``)."""
    assert np.array_equal(
        np.random.default_rng(0).permutation(len(case["pred"])), case["shuffle_perm"]
    )
    for v in _variants(case):
        table = case.get(f"{v}_shuffle_seed_results")
        if table is None:
            continue
        for seed, row in enumerate(table):
            r = dtu_eval(
                case["pred"],
                case["gt"],
                obs_mask=_obs_mask(case, v),
                plane=case[f"{v}_P"],
                seed=seed,
                **_options(case),
            )
            got = np.array([r.accuracy, r.completeness, r.overall])
            assert np.abs(got - row).max() <= TOL, (v, seed)


def test_from_files(case: dict[str, Any], tmp_path: Path) -> None:
    """The same numbers through PLY and MATLAB files (as a DTU evaluation folder holds)."""
    from scipy.io import savemat

    v = next((v for v in _variants(case) if f"{v}_ObsMask" in case), _variants(case)[0])
    om = _obs_mask(case, v)
    savemat(
        tmp_path / "ObsMask.mat",
        {"ObsMask": om.mask, "BB": case[f"{v}_BB"], "Res": np.array([[om.res]])},
    )
    savemat(tmp_path / "Plane.mat", {"P": np.asarray(case[f"{v}_P"]).reshape(4, 1)})
    write_ply(tmp_path / "pred.ply", case["pred"])
    write_ply(tmp_path / "gt.ply", case["gt"])
    r = evaluate_dtu_file(
        tmp_path / "pred.ply",
        tmp_path / "gt.ply",
        tmp_path / "ObsMask.mat",
        tmp_path / "Plane.mat",
        order=case["shuffle_perm"],
        **_options(case),
    )
    assert abs(r["overall"] - float(case[f"{v}_overall"])) <= TOL
