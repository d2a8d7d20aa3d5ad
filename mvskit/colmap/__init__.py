"""COLMAP: sparse models (reading and writing, text and binary), their conversion to the
MVSNet layout (``mvskit colmap2mvs``), structure-from-motion from photos with pycolmap
(``mvskit sfm``, :mod:`mvskit.colmap.sfm`; pycolmap is optional and imported only when
it runs) and the comparison of recovered cameras with known ones
(:mod:`mvskit.colmap.align`). Source views are chosen by the triangulation-angle score
(:mod:`mvskit.colmap.views`)."""

from mvskit.colmap.align import pose_errors, umeyama
from mvskit.colmap.views import angle_score, select_sources, view_scores

__all__ = ["angle_score", "pose_errors", "select_sources", "umeyama", "view_scores"]
