"""Line-by-line pre-validation of the text graph files read by ``gtsam.load2D``.

``gtsam.load2D`` reads its files with ``operator>>`` and silently skips lines it does not
understand (an unknown tag, a truncated line, a ``nan``), so a corrupted file loads as a
smaller or garbled graph. This module checks every line first and raises
:class:`~swf_gtsam.errors.DataFormatError` with ``file:line``.

Accepted lines (the subset of the ``load2D`` format that yields the poses, odometry and
bearing-range factors the loaders use), as ``TAG`` followed by this many fields:

==========================================  =====  ===============================================
tag                                         count  fields
==========================================  =====  ===============================================
``VERTEX2`` / ``VERTEX_SE2`` / ``VERTEX``   4      ``id x y theta``
``EDGE2`` / ``EDGE_SE2`` / ``EDGE`` /       11     ``id1 id2 dx dy dtheta`` + 6 covariance or
``ODOMETRY``                                       information entries
``BR``                                      6      ``pose_id landmark_id bearing range
                                                   bearing_sigma range_sigma``
``LANDMARK``                                7      ``pose_id landmark_id x y cxx cxy cyy``
==========================================  =====  ===============================================

Ids must be non-negative integers, every other field a finite number. Blank lines are allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from swf_gtsam.errors import DataFormatError

__all__ = ["GraphTextSummary", "check_graph_text"]

_VERTEX_TAGS = frozenset({"VERTEX2", "VERTEX_SE2", "VERTEX"})
_EDGE_TAGS = frozenset({"EDGE2", "EDGE_SE2", "EDGE", "ODOMETRY"})
_OBSERVATION_TAGS = frozenset({"BR", "LANDMARK"})

# tag -> (number of fields after the tag, number of leading integer ids)
_LAYOUT: dict[str, tuple[int, int]] = {
    **{tag: (4, 1) for tag in _VERTEX_TAGS},
    **{tag: (11, 2) for tag in _EDGE_TAGS},
    "BR": (6, 2),
    "LANDMARK": (7, 2),
}


@dataclass(frozen=True)
class GraphTextSummary:
    """What the pre-validation counted in a graph file.

    ``observations_before_pose`` counts observation lines whose pose had not yet appeared in
    an earlier vertex or edge line (``load2D`` would then initialise that pose at the origin).
    """

    n_lines: int
    n_vertices: int
    n_edges: int
    n_observations: int
    observations_before_pose: int


def check_graph_text(path: Path) -> GraphTextSummary:
    """Validate every line of ``path``; raise :class:`DataFormatError` naming ``file:line``."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise DataFormatError(f"{path}: file not found") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read file: {exc}") from exc

    n_vertices = n_edges = n_observations = early = 0
    seen_poses: set[int] = set()
    lines = text.splitlines()
    for lineno, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens:
            continue
        tag, fields = tokens[0], tokens[1:]
        ids = _check_line(path, lineno, tag, fields)
        if tag in _VERTEX_TAGS:
            n_vertices += 1
            seen_poses.add(ids[0])
        elif tag in _EDGE_TAGS:
            n_edges += 1
            seen_poses.update(ids)
        else:
            n_observations += 1
            early += ids[0] not in seen_poses
    if n_vertices + n_edges + n_observations == 0:
        raise DataFormatError(f"{path}: no vertex, edge or observation lines")
    return GraphTextSummary(len(lines), n_vertices, n_edges, n_observations, early)


def _check_line(path: Path, lineno: int, tag: str, fields: list[str]) -> list[int]:
    """Check one line's tag, field count and values; return its integer ids."""
    where = f"{path}:{lineno}"
    if tag not in _LAYOUT:
        known = ", ".join(sorted(_LAYOUT))
        raise DataFormatError(f"{where}: unknown tag {tag!r} (expected one of {known})")
    count, n_ids = _LAYOUT[tag]
    if len(fields) != count:
        raise DataFormatError(f"{where}: {tag} line has {len(fields)} fields, expected {count}")
    ids: list[int] = []
    for position, token in enumerate(fields[:n_ids], start=1):
        try:
            value = int(token)
        except ValueError:
            value = -1
        if value < 0:
            raise DataFormatError(f"{where}: field {position} ({token!r}) is not a non-negative id")
        ids.append(value)
    for position, token in enumerate(fields[n_ids:], start=n_ids + 1):
        try:
            number = float(token)
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise DataFormatError(f"{where}: field {position} ({token!r}) is not a finite number")
    return ids
