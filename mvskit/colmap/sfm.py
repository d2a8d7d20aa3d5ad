"""Structure-from-motion from a folder of photos with pycolmap (``mvskit sfm``), into an
MVSNet-format scan.

Phases, each with its progress bar:

1. **features**: the images are imported into a COLMAP database (one camera per image,
   or one shared camera, ``camera_mode``) and SIFT features extracted on the CPU;
2. **matching**: the pairs of :mod:`mvskit.colmap.pairs` (exhaustive or sequential) are
   matched and verified geometrically (two-view geometry with at least ``min_matches``
   inliers);
3. **mapping**: COLMAP's incremental mapper registers the images and triangulates points;
   the largest model is kept;
4. **undistortion**: COLMAP's undistorter turns the model and its images into pinhole
   cameras;
5. **import**: :func:`mvskit.colmap.convert.colmap_to_mvs` writes the MVSNet scan (view
   selection by triangulation angle, depth ranges from the sparse points).

Output (``OUT``, built in a temporary folder and renamed into place)::

    OUT/<scan>/images/%08d.<ext>    undistorted images, numbered by image name
    OUT/<scan>/cams/%08d_cam.txt    pinhole K (mvskit pixel convention), cam_from_world, range
    OUT/<scan>/pair.txt
    OUT/<scan>/views.json           view id -> image name
    OUT/sfm/database.db             COLMAP database: features, matches, verified geometries
    OUT/sfm/sparse/                 the model as mapped (binary; the distorted camera model)
    OUT/sfm/undistorted/            the pinhole model of the written images (binary)
    OUT/sfm.json                    options, per-image counts, per-phase seconds, versions

``OUT`` is a dataset root of the ``mvsnet`` kind: ``mvskit infer CKPT --data OUT``.
Poses and depths are in the reconstruction's arbitrary unit (structure-from-motion
recovers the scene up to scale); the depth ranges are in that unit too.

pycolmap is an optional dependency (``pip install 'mvskit[sfm]'``); without it,
:func:`run_sfm` raises :class:`SfmUnavailableError` and the rest of mvskit works.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from mvskit.colmap.convert import ConvertedView, colmap_to_mvs
from mvskit.colmap.model import MODEL_IDS
from mvskit.colmap.pairs import image_pairs, natural_key, pair_lines, resolve_matching
from mvskit.io.folder import atomic_folder
from mvskit.io.image import read_image, write_image
from mvskit.utils.atomic import atomic_write_text

#: file extensions read as images (case-insensitive), as COLMAP's image reader reads them
IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp")
CAMERA_MODES = ("auto", "single", "per_image")
#: an unregistered image with fewer SIFT features than this is reported as weakly textured
FEW_FEATURES = 500
#: calls per phase (progress granularity); each call handles a chunk of images or pairs
PROGRESS_STEPS = 20
PHASES = ("features", "matching", "mapping", "undistortion", "import")


class SfmError(RuntimeError):
    """Structure-from-motion failed (too few images, images COLMAP cannot read, images
    that did not register); the message says what happened and what to try."""


class SfmUnavailableError(SfmError):
    """pycolmap cannot be imported on this platform."""


def load_pycolmap() -> Any:
    """The ``pycolmap`` module, or :class:`SfmUnavailableError` saying how to get it."""
    try:
        # lazy: optional heavy dependency (pycolmap has no wheel on some platforms)
        import pycolmap
    except ImportError as exc:
        raise SfmUnavailableError(
            f"structure-from-motion needs pycolmap, which cannot be imported here ({exc}); "
            "install it with `pip install 'mvskit[sfm]'` (or `pip install pycolmap`); "
            "every other mvskit command works without it"
        ) from None
    return pycolmap


def pycolmap_available() -> bool:
    """Whether :func:`load_pycolmap` would succeed."""
    try:
        load_pycolmap()
    except SfmUnavailableError:
        return False
    return True


@dataclass(frozen=True)
class SfmOptions:
    """Settings of :func:`run_sfm` (the defaults are COLMAP's unless said otherwise).

    Attributes:
        matching: ``auto``, ``exhaustive`` or ``sequential`` (:mod:`mvskit.colmap.pairs`).
        overlap: sequential matching: neighbours matched after each image.
        camera_model: COLMAP camera model estimated by the mapper (``SIMPLE_RADIAL``:
            one focal length, principal point, one radial coefficient); the output is
            always undistorted to ``PINHOLE``.
        camera_mode: ``auto`` (COLMAP's default, which gives every image its own camera),
            ``single`` (one camera for all photos: one camera at a fixed zoom) or
            ``per_image``.
        max_image_size: SIFT runs on images downscaled to at most this many pixels on the
            long side (COLMAP's 3200 when ``None``).
        max_features: SIFT features kept per image.
        peak_threshold: SIFT's contrast threshold; lower finds more features in weak
            texture.
        min_matches: inliers a pair needs to be verified, and to be used by the mapper.
        init_min_tri_angle: triangulation angle (degrees) the mapper's first pair needs;
            lower for photos taken from nearby positions.
        abs_pose_min_inliers: 2D-3D inliers an image needs to be registered.
        num_threads: CPU threads (-1: all).
        seed: random seed of RANSAC and the mapper (results repeat with one thread).
        allow_partial: go on with the registered images when some do not register
            (at least 2 must); otherwise that is an error.
        percentiles, margin, num_depth, max_sources: the depth ranges and source views of
            the MVSNet import (:func:`~mvskit.colmap.convert.colmap_to_mvs`).
        verbose: show COLMAP's own log (hidden, apart from errors, otherwise).
    """

    matching: str = "auto"
    overlap: int = 10
    camera_model: str = "SIMPLE_RADIAL"
    camera_mode: str = "auto"
    max_image_size: int | None = None
    max_features: int = 8192
    peak_threshold: float = 0.02 / 3
    min_matches: int = 15
    init_min_tri_angle: float = 16.0
    abs_pose_min_inliers: int = 30
    num_threads: int = -1
    seed: int = 0
    allow_partial: bool = False
    percentiles: tuple[float, float] = (1.0, 99.0)
    margin: float = 0.1
    num_depth: int = 192
    max_sources: int = 10
    verbose: bool = False

    def __post_init__(self) -> None:
        for name in (
            "overlap",
            "max_features",
            "min_matches",
            "abs_pose_min_inliers",
            "num_threads",
            "seed",
            "num_depth",
            "max_sources",
        ):
            value = getattr(self, name)
            if isinstance(value, float) and value.is_integer():
                object.__setattr__(self, name, int(value))  # 15.0 from a YAML or JSON file
            elif not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        resolve_matching(self.matching, 0)
        checks = [
            (self.overlap >= 1, f"overlap must be at least 1, got {self.overlap}"),
            (
                self.camera_model in MODEL_IDS,
                f"unknown camera model {self.camera_model!r} (known: {', '.join(MODEL_IDS)})",
            ),
            (
                self.camera_mode in CAMERA_MODES,
                f"camera_mode must be one of {', '.join(CAMERA_MODES)}, got {self.camera_mode!r}",
            ),
            (
                self.max_image_size is None or self.max_image_size >= 16,
                f"max_image_size must be at least 16 pixels, got {self.max_image_size}",
            ),
            (self.max_features >= 1, f"max_features must be positive, got {self.max_features}"),
            (
                self.peak_threshold > 0,
                f"peak_threshold must be positive, got {self.peak_threshold}",
            ),
            (self.min_matches >= 5, f"min_matches must be at least 5, got {self.min_matches}"),
            (
                0 < self.init_min_tri_angle < 90,
                f"init_min_tri_angle must be in (0, 90) degrees, got {self.init_min_tri_angle}",
            ),
            (
                self.abs_pose_min_inliers >= 3,
                f"abs_pose_min_inliers must be at least 3, got {self.abs_pose_min_inliers}",
            ),
            (
                self.num_threads == -1 or self.num_threads >= 1,
                f"num_threads must be -1 (all) or positive, got {self.num_threads}",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)


@dataclass(frozen=True)
class ImageStats:
    """What the database and the model say about one input image."""

    name: str
    features: int
    verified_pairs: int
    registered: bool
    points: int = 0


@dataclass
class SfmReport:
    """The outcome of :func:`run_sfm` (also written to ``OUT/sfm.json``).

    Attributes:
        out: the output folder (a dataset root); ``scan_dir`` = ``out / scan``.
        images: every input image, in natural name order, with its counts.
        matching: the matching mode used (``auto`` resolved); ``pairs`` matched,
            ``verified_pairs`` with at least ``min_matches`` inliers.
        models: registered images of each model the mapper made, largest first (the
            first is the one kept).
        points: 3-D points of the kept model; ``reprojection_error`` its mean (pixels),
            ``track_length`` its mean track length.
        views: the converted views (depth ranges, sources) of the scan.
        seconds: wall time of each phase.
        cropped_to: ``(H, W)`` the undistorted images were cropped to (bottom and right),
            when their sizes differed; ``None`` when they did not.
    """

    out: Path
    scan: str
    images: list[ImageStats]
    matching: str
    pairs: int
    verified_pairs: int
    models: list[int]
    points: int
    reprojection_error: float
    track_length: float
    views: list[ConvertedView]
    seconds: dict[str, float]
    cropped_to: tuple[int, int] | None
    options: SfmOptions
    versions: dict[str, str] = field(default_factory=dict)

    @property
    def scan_dir(self) -> Path:
        return self.out / self.scan

    @property
    def registered(self) -> list[str]:
        return [i.name for i in self.images if i.registered]

    @property
    def unregistered(self) -> list[str]:
        return [i.name for i in self.images if not i.registered]

    def to_dict(self) -> dict[str, Any]:
        return {
            "scan": self.scan,
            "images": len(self.images),
            "registered": len(self.registered),
            "unregistered": self.unregistered,
            "matching": self.matching,
            "pairs": self.pairs,
            "verified_pairs": self.verified_pairs,
            "models": self.models,
            "points": self.points,
            "mean_reprojection_error_px": self.reprojection_error,
            "mean_track_length": self.track_length,
            "seconds": self.seconds,
            "cropped_to": self.cropped_to,
            "options": asdict(self.options),
            "versions": self.versions,
            "per_image": [asdict(i) for i in self.images],
            "views": [asdict(v) for v in self.views],
        }


def list_images(folder: str | os.PathLike[str]) -> list[str]:
    """Image file names directly in ``folder`` (:data:`IMAGE_EXTENSIONS`, hidden files
    and sub-folders skipped), in natural order.

    Raises:
        NotADirectoryError: ``folder`` is not a folder.
        SfmError: fewer than two images.
    """
    root = Path(folder)
    if not root.is_dir():
        raise NotADirectoryError(f"{root}: not an image folder")
    names = sorted(
        (
            p.name
            for p in root.iterdir()
            if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_EXTENSIONS
        ),
        key=natural_key,
    )
    if len(names) < 2:
        raise SfmError(
            f"{root}: found {len(names)} image{'' if len(names) == 1 else 's'} "
            f"({', '.join(IMAGE_EXTENSIONS)}, sub-folders not searched); "
            "structure-from-motion needs at least 2 overlapping photos"
        )
    return names


def default_scan_name(images: str | os.PathLike[str]) -> str:
    """The image folder's name, or its parent's when it is called ``images``."""
    path = Path(images).resolve()
    name = path.parent.name if path.name.lower() == "images" and path.parent.name else path.name
    return name or "scan"


def _chunks(items: Sequence[Any], minimum: int = 1) -> Iterator[Sequence[Any]]:
    size = max(minimum, math.ceil(len(items) / PROGRESS_STEPS))
    for k in range(0, len(items), size):
        yield items[k : k + size]


@contextlib.contextmanager
def _colmap_log(pycolmap: Any, verbose: bool) -> Iterator[None]:
    """COLMAP's log below errors is hidden unless ``verbose``."""
    log = pycolmap.logging
    saved = log.minloglevel
    if not verbose:
        log.minloglevel = 2
    try:
        yield
    finally:
        log.minloglevel = saved


class _Phases:
    """One tqdm bar per phase, and the wall time of each."""

    def __init__(self, progress: bool) -> None:
        self.progress = progress
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def run(self, name: str, total: int, unit: str) -> Iterator[tqdm]:
        start = time.perf_counter()
        bar = tqdm(total=total, desc=name, unit=unit, disable=not self.progress, file=sys.stderr)
        try:
            yield bar
        finally:
            bar.close()
            self.seconds[name] = round(time.perf_counter() - start, 3)


def _extract(pc: Any, db: Path, images: Path, names: list[str], o: SfmOptions, bar: tqdm) -> None:
    mode = {
        "auto": pc.CameraMode.AUTO,
        "single": pc.CameraMode.SINGLE,
        "per_image": pc.CameraMode.PER_IMAGE,
    }[o.camera_mode]
    reader = pc.ImageReaderOptions()
    reader.camera_model = o.camera_model
    pc.Database.open(db).close()
    # cameras are assigned once, for all images; extraction then runs in chunks (a bar step
    # each) on the images already in the database, which keep their cameras
    pc.import_images(db, images, camera_mode=mode, image_names=names, options=reader)
    extraction = pc.FeatureExtractionOptions()
    extraction.num_threads = o.num_threads
    if o.max_image_size is not None:
        extraction.max_image_size = o.max_image_size
    extraction.sift.max_num_features = o.max_features
    extraction.sift.peak_threshold = o.peak_threshold
    threads = (os.cpu_count() or 1) if o.num_threads == -1 else o.num_threads
    for chunk in _chunks(names, minimum=threads):
        pc.extract_features(
            db,
            images,
            image_names=list(chunk),
            camera_mode=mode,
            reader_options=reader,
            extraction_options=extraction,
            device=pc.Device.cpu,
        )
        bar.update(len(chunk))


def _match(
    pc: Any,
    db: Path,
    work: Path,
    names: list[str],
    pairs: list[tuple[int, int]],
    o: SfmOptions,
    bar: tqdm,
) -> None:
    matching = pc.FeatureMatchingOptions()
    matching.num_threads = o.num_threads
    verification = pc.TwoViewGeometryOptions()
    verification.min_num_inliers = o.min_matches
    verification.ransac.random_seed = o.seed
    listing = work / "pairs.txt"
    # COLMAP's imported-pairs matcher on chunks of the list, a bar step each
    for chunk in _chunks(pairs, minimum=50):
        listing.write_text(pair_lines(names, chunk), encoding="utf-8")
        pairing = pc.ImportedPairingOptions()
        pairing.match_list_path = listing
        pc.match_image_pairs(
            db,
            matching_options=matching,
            pairing_options=pairing,
            verification_options=verification,
            device=pc.Device.cpu,
        )
        bar.update(len(chunk))
    listing.unlink()


def _database_stats(pc: Any, db: Path, names: list[str], min_matches: int):
    """``(features per name, verified pairs per name, verified pair count)``; names
    COLMAP could not read are missing from the first."""
    database = pc.Database.open(db)
    try:
        by_id = {img.image_id: img.name for img in database.read_all_images()}
        features = {n: int(database.num_keypoints_for_image(i)) for i, n in by_id.items()}
        verified = dict.fromkeys(names, 0)
        total = 0
        pair_ids, geometries = database.read_two_view_geometries()
        for pair_id, geometry in zip(pair_ids, geometries):
            if len(geometry.inlier_matches) < min_matches:
                continue
            total += 1
            for image_id in pc.pair_id_to_image_pair(pair_id):
                name = by_id.get(int(image_id))
                if name in verified:
                    verified[name] += 1
    finally:
        database.close()
    return features, verified, total


def registration_advice(
    stats: Sequence[ImageStats], models: Sequence[int], matching: str, options: SfmOptions
) -> str:
    """What went wrong with the images that did not register, and what to try."""
    missing = [s for s in stats if not s.registered]
    lines = []
    few = [s for s in missing if s.features < FEW_FEATURES]
    if few:
        lines.append(
            f"{_names(few)} {'has' if len(few) == 1 else 'have'} fewer than {FEW_FEATURES} "
            "SIFT features (blur, darkness, weak texture or a small image): try "
            f"--peak-threshold {options.peak_threshold / 3:.4g} (now "
            f"{options.peak_threshold:.4g}) or sharper, larger photos"
        )
    alone = [s for s in missing if s.verified_pairs == 0 and s.features >= FEW_FEATURES]
    if alone:
        more = (
            f"--matching exhaustive (now sequential) or a larger --overlap (now {options.overlap})"
            if matching == "sequential"
            else "photos in between"
        )
        lines.append(
            f"{_names(alone)} share{'s' if len(alone) == 1 else ''} no verified pair "
            f"with any other image: take photos with more overlap (neighbours should share "
            f"60-80 % of the view), {more}, or --min-matches {max(5, options.min_matches // 2)} "
            f"(now {options.min_matches})"
        )
    posed = [s for s in missing if s.verified_pairs > 0]
    if posed:
        lines.append(
            f"{_names(posed)} matched other images but could not be posed: try "
            f"--abs-pose-min-inliers {max(3, options.abs_pose_min_inliers // 2)} (now "
            f"{options.abs_pose_min_inliers}), more features with --peak-threshold "
            f"{options.peak_threshold / 3:.4g}"
            + (
                ", or --camera-mode single when one camera at a fixed zoom took every photo"
                if options.camera_mode != "single"
                else ""
            )
        )
    if len(models) > 1:
        lines.append(
            f"the images fell into {len(models)} separate models "
            f"({', '.join(str(m) for m in models)} images): the groups do not overlap "
            "enough; add photos that bridge them"
        )
    if not options.allow_partial and sum(s.registered for s in stats) >= 2:
        lines.append("or pass --allow-partial to go on with the registered images")
    return "; ".join(lines)


def _names(stats: Sequence[ImageStats], limit: int = 8) -> str:
    shown = ", ".join(
        f"{s.name} ({s.features} features, {s.verified_pairs} verified pairs)"
        for s in stats[:limit]
    )
    return shown + (f" and {len(stats) - limit} more" if len(stats) > limit else "")


def _mapper_options(pc: Any, o: SfmOptions, num_images: int) -> Any:
    mapping = pc.IncrementalPipelineOptions()
    mapping.num_threads = int(o.num_threads)
    mapping.random_seed = int(o.seed)
    mapping.min_num_matches = int(o.min_matches)
    mapping.min_model_size = min(3, num_images)
    mapping.mapper.init_min_tri_angle = float(o.init_min_tri_angle)
    mapping.mapper.abs_pose_min_num_inliers = int(o.abs_pose_min_inliers)
    mapping.mapper.random_seed = int(o.seed)
    mapping.triangulation.random_seed = int(o.seed)
    return mapping


def _crop_to_common_size(pc: Any, dense: Path) -> tuple[int, int] | None:
    """Crops the undistorted images (bottom and right; ``K`` stays valid) to the smallest
    height and width among them and updates the model's cameras: each camera's undistorted
    image has its own size, and an MVSNet sample needs one. Returns the size when any
    image was cropped."""
    model = pc.Reconstruction(dense / "sparse")
    cams = model.cameras
    H = min(int(c.height) for c in cams.values())
    W = min(int(c.width) for c in cams.values())
    if all((int(c.height), int(c.width)) == (H, W) for c in cams.values()):
        return None
    for image_id in model.reg_image_ids():
        image = model.image(image_id)
        cam = cams[image.camera_id]
        if (int(cam.height), int(cam.width)) != (H, W):
            path = dense / "images" / image.name
            write_image(path, read_image(path)[:H, :W])
    for cam in cams.values():
        cam.height, cam.width = H, W
    model.write(dense / "sparse")
    return H, W


def run_sfm(
    images: str | os.PathLike[str],
    out: str | os.PathLike[str],
    options: SfmOptions | None = None,
    *,
    scan: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> SfmReport:
    """Structure-from-motion on the photos in ``images`` into the dataset root ``out``
    (see the module docstring for the phases and the output).

    Args:
        scan: name of the scan folder (default :func:`default_scan_name`).

    Raises:
        SfmUnavailableError: pycolmap is missing.
        SfmError: fewer than 2 images, images COLMAP cannot read, no model, or images
            that did not register (unless ``options.allow_partial``); the message names
            the images and what to try.
        FileExistsError: ``out`` exists and ``overwrite`` is false.
    """
    o = options or SfmOptions()
    pc = load_pycolmap()
    image_dir = Path(images)
    names = list_images(image_dir)
    scan_name = scan or default_scan_name(image_dir)
    if scan_name in ("sfm", "sfm.json") or "/" in scan_name or scan_name.startswith("."):
        raise ValueError(f"scan name {scan_name!r} is reserved or not a plain folder name")
    matching = resolve_matching(o.matching, len(names))
    pairs = image_pairs(matching, len(names), o.overlap)
    phases = _Phases(progress)
    pc.set_random_seed(o.seed)
    with atomic_folder(out, overwrite=overwrite) as tmp, _colmap_log(pc, o.verbose):
        work = tmp / "sfm"
        work.mkdir()
        db = work / "database.db"
        with phases.run("features", len(names), "image") as bar:
            _extract(pc, db, image_dir, names, o, bar)
        features = _database_stats(pc, db, names, o.min_matches)[0]
        unread = [n for n in names if n not in features]
        if unread:
            raise SfmError(
                f"COLMAP could not read {len(unread)} of {len(names)} images in {image_dir}: "
                f"{', '.join(unread[:8])}{' ...' if len(unread) > 8 else ''} (corrupt files "
                "or unsupported formats; convert them to JPEG or PNG, or move them out)"
            )
        with phases.run("matching", len(pairs), "pair") as bar:
            _match(pc, db, work, names, pairs, o, bar)
        features, verified, num_verified = _database_stats(pc, db, names, o.min_matches)

        with phases.run("mapping", len(names), "image") as bar:

            def step() -> None:
                if bar.n < bar.total:
                    bar.update(1)

            def first_pair() -> None:
                step()
                step()

            models = pc.incremental_mapping(
                db,
                image_dir,
                work / "models",
                options=_mapper_options(pc, o, len(names)),
                initial_image_pair_callback=first_pair,
                next_image_callback=step,
            )
            ranked = sorted(models.values(), key=lambda r: -r.num_reg_images())
            best = ranked[0] if ranked else None
            bar.n = best.num_reg_images() if best is not None else 0
            bar.refresh()
        registered = (
            {best.image(i).name for i in best.reg_image_ids()} if best is not None else set()
        )
        points_seen: dict[str, int] = {}
        if best is not None:
            for image_id in best.reg_image_ids():
                image = best.image(image_id)
                points_seen[image.name] = int(image.num_points3D)
        stats = [
            ImageStats(n, features[n], verified[n], n in registered, points_seen.get(n, 0))
            for n in names
        ]
        sizes = [r.num_reg_images() for r in ranked]
        if best is None or len(registered) < 2:
            raise SfmError(
                f"structure-from-motion made no model of {image_dir}: "
                f"{num_verified} of {len(pairs)} matched pairs were verified "
                f"(at least {o.min_matches} inliers) and the mapper found no initial pair "
                f"with a triangulation angle of {o.init_min_tri_angle:g} degrees; try "
                f"--init-min-tri-angle {max(1.0, o.init_min_tri_angle / 4):g} when the "
                "photos were taken from nearby positions, more features with "
                f"--peak-threshold {o.peak_threshold / 3:.4g}; "
                + (registration_advice(stats, sizes, matching, o) or "more overlapping photos")
            )
        if len(registered) < len(names) and not o.allow_partial:
            missing = [s.name for s in stats if not s.registered]
            raise SfmError(
                f"structure-from-motion registered {len(registered)} of {len(names)} images "
                f"of {image_dir}; not registered: {', '.join(missing[:12])}"
                f"{' ...' if len(missing) > 12 else ''}. "
                + registration_advice(stats, sizes, matching, o)
            )
        sparse = work / "sparse"
        sparse.mkdir()
        best.write(sparse)
        shutil.rmtree(work / "models")

        kept = [n for n in names if n in registered]
        dense = work / "dense"
        with phases.run("undistortion", len(kept), "image") as bar:
            for chunk in _chunks(kept):
                pc.undistort_images(
                    dense, sparse, image_dir, image_names=list(chunk), num_threads=o.num_threads
                )
                bar.update(len(chunk))
            cropped = _crop_to_common_size(pc, dense)
        with phases.run("import", 1, "scan") as bar:
            views = colmap_to_mvs(
                dense,
                tmp / scan_name,
                percentiles=o.percentiles,
                margin=o.margin,
                num_depth=o.num_depth,
                max_sources=o.max_sources,
            )
            os.replace(dense / "sparse", work / "undistorted")
            shutil.rmtree(dense)
            bar.update(1)
        report = SfmReport(
            out=Path(out),
            scan=scan_name,
            images=stats,
            matching=matching,
            pairs=len(pairs),
            verified_pairs=num_verified,
            models=sizes,
            points=int(best.num_points3D()),
            reprojection_error=float(best.compute_mean_reprojection_error()),
            track_length=float(best.compute_mean_track_length()),
            views=views,
            seconds=phases.seconds,
            cropped_to=cropped,
            options=o,
            versions={"pycolmap": str(pc.__version__), "colmap": str(pc.COLMAP_version)},
        )
        atomic_write_text(
            tmp / "sfm.json", json.dumps(report.to_dict(), indent=1, default=str) + "\n"
        )
    return report
