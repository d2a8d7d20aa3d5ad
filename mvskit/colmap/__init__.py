"""COLMAP sparse models: reading (text and binary), and conversion to the MVSNet layout
(``mvskit colmap2mvs``). Source views are chosen by the triangulation-angle score
(:mod:`mvskit.colmap.views`)."""

from mvskit.colmap.views import angle_score, select_sources, view_scores

__all__ = ["angle_score", "select_sources", "view_scores"]
