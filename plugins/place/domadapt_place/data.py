"""Datasets of place recognition: one pass of a route (reference map or queries) per source.

A place recognition recipe names two sources, one per domain: the reference pass (``data.source``, e.g. RGB at
9 AM) and the query pass (``data.target``, e.g. thermal at 5 AM), each with its own ``pass_name`` (``pass`` is a
Python keyword, so the option is spelled ``pass_name``). :meth:`load` returns a :class:`PlaceImages` whose items
are ``(image, target)``: ``image`` float32 (C, H, W) in [0, 1] read by its mode
(:func:`domadapt.data.imageio.read_image`: 8-bit divided by 255, 16-bit by the source's ``depth`` rule), and
``target`` a dict ``{"position": [east_m, north_m], "frame": int, "name": str}``. ``target(i)`` gives the same
dict without reading the image, so the task can read every position first.

Splits: ``train`` holds the images the invariance learner trains on (unpaired; their positions are never used
by it), ``test`` the passes the task evaluates.

Layouts:

* ``vpr_folder``: the layout of Pittsburgh / Tokyo 24/7 style VPR benchmarks, ``<root>/<split_dir>/database/``
  and ``<root>/<split_dir>/queries/``, positions in the file names: fields split by ``@``, field 1 the UTM
  easting and field 2 the northing in metres (``@0585358.98@4477339.78@...@.jpg``). With ``layout: frames``,
  frame-aligned sequences (Partitioned Nordland's seasons, Alderley's day and night passes):
  ``<root>/<split_dir>/<pass_name>/`` of frame-numbered files, the frame the number in each name and the
  position ``(frame * frame_spacing, 0)``.
* ``csv_poses``: a CSV per pass, ``<root>/<csv>`` with the header ``filename,x,y`` (metres, any planar frame;
  an optional ``frame`` column), file names relative to ``root`` or to ``images_dir``.
* ``kaist_multispectral``: the KAIST multispectral sequences as the MDI paper used them (Han et al., ICRA 2020,
  Sec. V-A): RGB at 9 AM as reference, thermal at 5 AM as query, as CSV passes (``docs/place_data.md``).

Every pass is checked when it is loaded, before any training starts, from the files' headers only
(:func:`domadapt.data.imageio.image_header`): each file has a position, exists, and all files share one size,
channel count and bit depth. A failure is one :class:`~domadapt.errors.DataError` line naming the file.

The sources live in :mod:`.data_vpr`, :mod:`.data_csv` and :mod:`.data_kaist`, the pass dataset and its header
check in :mod:`.data_pass`; this module gathers their names.
"""

from __future__ import annotations

from .data_csv import CSVPosesDataset, load_csv_pass
from .data_kaist import KAIST_COUNTS, KAISTDataset
from .data_pass import PlaceImages, check_pass_headers
from .data_vpr import (FRAME_PATTERN, VPR_PATTERN, VPRFolderDataset, load_frame_pass, load_vpr_pass,
                       parse_frame_name, parse_vpr_name)

__all__ = ["PlaceImages", "VPRFolderDataset", "CSVPosesDataset", "KAISTDataset", "parse_vpr_name",
           "parse_frame_name", "load_vpr_pass", "load_frame_pass", "load_csv_pass", "check_pass_headers",
           "VPR_PATTERN", "FRAME_PATTERN", "KAIST_COUNTS"]
