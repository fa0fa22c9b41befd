"""Putting every stream on one time base: cleaning, clock offsets, resampling."""

from gins.align.pipeline import AlignResult, align

__all__ = ["AlignResult", "align"]
