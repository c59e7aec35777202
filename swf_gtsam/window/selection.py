"""Which states leave the window: the same decisions for every linearization policy.

- **By count** (the paper): keep the newest ``max_poses`` poses; keep at most ``max_landmarks``
  active landmarks; the landmark observed least recently goes first (ties: lowest key).
  When landmarks must go, ``min_old_landmarks`` old landmarks stay, read one of two ways
  (design page section 8):

  - ``"with_prior"``: at least ``min_old_landmarks`` landmarks that have a prior remain active
    (a landmark with a prior is skipped while leaving would break that);
  - ``"earliest"``: the ``min_old_landmarks`` landmarks that entered first are never
    marginalized.
- **By time** (GTSAM's rule): every state whose timestamp is older than ``newest - lag``.

Nothing here depends on estimates, only on the structure and the timestamps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence, Set
from enum import Enum

from swf_gtsam.errors import ConfigurationError

__all__ = [
    "OldLandmarkRule",
    "parse_old_landmark_rule",
    "expired_by_lag",
    "poses_over_count",
    "landmarks_over_count",
]


class OldLandmarkRule(str, Enum):
    """The two readings of the paper's "at least two old landmarks stay" rule."""

    WITH_PRIOR = "with_prior"
    EARLIEST = "earliest"


def parse_old_landmark_rule(value: OldLandmarkRule | str) -> OldLandmarkRule:
    """A rule from its name; ``ConfigurationError`` naming a bad one."""
    try:
        return OldLandmarkRule(value)
    except ValueError as exc:
        raise ConfigurationError(
            f"unknown old_landmark_rule {value!r}; use 'with_prior' or 'earliest'"
        ) from exc


def expired_by_lag(timestamps: Mapping[int, float], lag: float) -> list[int]:
    """Keys whose timestamp is older than ``newest - lag`` (GTSAM's fixed-lag rule)."""
    if not timestamps:
        return []
    horizon = max(timestamps.values()) - lag
    return sorted(k for k, t in timestamps.items() if t < horizon)


def poses_over_count(poses_oldest_first: Sequence[int], max_poses: int) -> list[int]:
    """The oldest poses beyond the newest ``max_poses``."""
    excess = len(poses_oldest_first) - max_poses
    return list(poses_oldest_first[:excess]) if excess > 0 else []


def landmarks_over_count(
    landmarks: Sequence[int],
    last_seen: Mapping[int, int],
    entry_order: Mapping[int, int],
    with_prior: Set[int],
    leaving_anyway: Set[int],
    max_landmarks: int,
    min_old_landmarks: int,
    rule: OldLandmarkRule,
) -> list[int]:
    """Landmarks to marginalize so that at most ``max_landmarks`` stay active.

    Args:
        landmarks: the active landmarks.
        last_seen: per landmark, the sequence number of its newest observation.
        entry_order: per landmark, the sequence number at which it entered.
        with_prior: landmarks that are states of the current marginal prior.
        leaving_anyway: landmarks already leaving by another rule.
        max_landmarks: the cap.
        min_old_landmarks: how many old landmarks must stay (see module docstring).
        rule: which reading of that rule.
    """
    staying = [k for k in landmarks if k not in leaving_anyway]
    excess = len(staying) - max_landmarks
    if excess <= 0:
        return []
    protected: set[int] = set()
    if rule is OldLandmarkRule.EARLIEST:
        protected = set(sorted(staying, key=lambda k: (entry_order[k], k))[:min_old_landmarks])
    prior_left = sum(1 for k in staying if k in with_prior)
    out: list[int] = []
    for k in sorted(staying, key=lambda k: (last_seen[k], k)):
        if len(out) == excess:
            break
        if k in protected:
            continue
        if rule is OldLandmarkRule.WITH_PRIOR and k in with_prior:
            if prior_left <= min_old_landmarks:
                continue
            prior_left -= 1
        out.append(k)
    return out
