"""Task modules; importing this package registers every task and its Gymnasium id."""

from lcgym.tasks import maze, metaworld, parking

__all__ = ["maze", "metaworld", "parking"]
