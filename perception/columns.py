"""The packed columns that the perception heads learn from and write (torch-free, so that the
dataset can fill them without importing torch)."""
from __future__ import annotations

from enum import IntEnum


class AgentColumn(IntEnum):
    """The columns of the agent targets (..., 7), as the dataset's samples hold them."""

    X = 0  # [m] ego frame
    Y = 1  # [m]
    YAW = 2  # [rad]
    LENGTH = 3  # [m]
    WIDTH = 4  # [m]
    SPEED = 5  # [m/s]
    CLASS = 6  # agent class index


class DetectionBoxColumn(IntEnum):
    """The columns of Detections.boxes (..., 4)."""

    X = 0  # [m] ego frame
    Y = 1  # [m]
    LENGTH = 2  # [m]
    WIDTH = 3  # [m]
