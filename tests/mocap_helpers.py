"""Shared helpers for the motion-capture tests (not a conftest: plain functions)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def cmu_path() -> Path:
    """The CMU folder, skipping (or failing with GKPCA_REQUIRE_DATA=1) when absent."""
    root = Path(os.environ.get("GKPCA_DATA", REPO.parent / "shared" / "data"))
    cmu = root / "cmu"
    if not (cmu / "35_01.bvh").is_file():
        msg = f"CMU data not found at {cmu} (set GKPCA_DATA)"
        if os.environ.get("GKPCA_REQUIRE_DATA") == "1":
            pytest.fail(msg)
        pytest.skip(msg)
    return cmu


# A small non-CMU skeleton: Y-up biped-ish tree with mixed channel orders, a joint
# with position channels, and several End Sites.
TINY_BVH = """HIERARCHY
ROOT pelvis
{
  OFFSET 0 10 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT thigh
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT shin
    {
      OFFSET 0 -4 0
      CHANNELS 1 Xrotation
      End Site
      {
        OFFSET 0 -4 1
      }
    }
  }
  JOINT chest
  {
    OFFSET 0 3 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT arm
    {
      OFFSET 2 1 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 3 0 0
      }
    }
    JOINT head
    {
      OFFSET 0 2 0
      CHANNELS 2 Xrotation Yrotation
      End Site
      {
        OFFSET 0 1.5 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
"""
TINY_CHANNELS = 6 + 3 + 1 + 3 + 6 + 2


def tiny_bvh_text(n_frames: int = 3, seed: int = 0, newline: str = "\n") -> str:
    """TINY_BVH with ``n_frames`` random frames (arm position channels = its offset + jitter)."""
    rng = np.random.default_rng(seed)
    head = TINY_BVH.replace("Frames: 3", f"Frames: {n_frames}")
    rows = []
    for _ in range(n_frames):
        v = rng.uniform(-170, 170, TINY_CHANNELS)
        v[0:3] = rng.uniform(-5, 5, 3) + [0, 10, 0]
        v[13:16] = [2, 1, 0] + rng.uniform(-0.2, 0.2, 3)
        rows.append(" ".join(f"{x:.6f}" for x in v))
    text = head + "\n".join(rows) + "\n"
    return text.replace("\n", newline)


TINY_ASF = """# a small non-CMU skeleton
:version 1.10
:name tiny
:units
  mass 1.0
  length 1.0
  angle deg
:documentation
  test skeleton
:root
  order TX TY TZ RZ RY RX
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    id 1
    name spine
    direction 0 1 0
    length 3
    axis 0 0 0 XYZ
    dof rx ry rz
    limits (-30 30)
           (-30 30)
           (-30 30)
  end
  begin
    id 2
    name upperarm
    direction 1 0 0
    length 2
    axis 0 0 90 XYZ
    dof rx
    limits (-90 90)
  end
  begin
    id 3
    name forearm
    direction 1 0 0
    length 1.5
    axis 0 0 0 XYZ
    dof rz rx
  end
  begin
    id 4
    name neck
    direction 0 1 0
    length 1
    axis 10 20 30 XYZ
  end
:hierarchy
  begin
    root spine
    spine upperarm neck
    upperarm forearm
  end
"""


def tiny_amc_text(n_frames: int = 2, seed: int = 0) -> str:
    """AMC frames for TINY_ASF with random angles."""
    rng = np.random.default_rng(seed)
    out = ["#!OML:ASF tiny.asf", ":FULLY-SPECIFIED", ":DEGREES"]
    for f in range(1, n_frames + 1):
        out.append(str(f))
        r = rng.uniform(-90, 90, 9)
        out.append(f"root {r[0]:.5f} {r[1]:.5f} {r[2]:.5f} {r[3]:.5f} {r[4]:.5f} {r[5]:.5f}")
        out.append(f"spine {r[6]:.5f} {r[7]:.5f} {r[8]:.5f}")
        out.append(f"upperarm {rng.uniform(-90, 90):.5f}")
        out.append(f"forearm {rng.uniform(-90, 90):.5f} {rng.uniform(-90, 90):.5f}")
    return "\n".join(out) + "\n"


def pairwise_distances(X: np.ndarray) -> np.ndarray:
    """Euclidean distances between the rows of ``X``."""
    sq = np.sum(X * X, axis=1)
    return np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2 * X @ X.T, 0.0))
