"""Task modules; importing this package registers every task and its Gymnasium id."""

from lcgym.tasks import metaworld

__all__ = ["metaworld"]
