"""Readers and writers of the MVSNet-family file formats.

- cameras: :func:`read_cam` / :func:`write_cam` (``*_cam.txt``, :class:`Camera`)
- view pairs: :func:`read_pair` / :func:`write_pair` (``pair.txt``, :class:`ViewPair`)
- maps: :func:`read_pfm` / :func:`write_pfm`
- images and masks: :func:`read_image`, :func:`write_image`, :func:`read_mask`,
  :func:`write_mask`
- split lists: :func:`read_list` / :func:`write_list`
- point clouds: :func:`read_ply` / :func:`write_ply` (:mod:`mvskit.io.ply`)

Every reader checks what it reads and raises :class:`DataError` (a ``ValueError``) naming
the file and line; a missing file raises :class:`MissingFileError` (also a
``FileNotFoundError``). Every writer is atomic: a temporary file, then a rename.
"""

from mvskit.io.cam import Camera, format_cam, parse_cam, read_cam, write_cam
from mvskit.io.errors import DataError, DatasetError, MissingFileError, Problem
from mvskit.io.image import (
    find_image,
    image_size,
    read_image,
    read_mask,
    write_image,
    write_mask,
)
from mvskit.io.lists import read_list, write_list
from mvskit.io.pair import ViewPair, format_pair, parse_pair, read_pair, write_pair
from mvskit.io.pfm import decode_pfm, encode_pfm, pfm_size, read_pfm, write_pfm
from mvskit.io.ply import PlyPoints, PlyWriter, read_ply, write_ply

__all__ = [
    "Camera",
    "DataError",
    "DatasetError",
    "MissingFileError",
    "PlyPoints",
    "PlyWriter",
    "Problem",
    "ViewPair",
    "decode_pfm",
    "encode_pfm",
    "find_image",
    "format_cam",
    "format_pair",
    "image_size",
    "parse_cam",
    "parse_pair",
    "pfm_size",
    "read_cam",
    "read_image",
    "read_list",
    "read_mask",
    "read_pair",
    "read_pfm",
    "read_ply",
    "write_cam",
    "write_image",
    "write_list",
    "write_mask",
    "write_pair",
    "write_pfm",
    "write_ply",
]
