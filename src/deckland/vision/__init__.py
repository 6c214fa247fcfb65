"""Deck detection on pixels: ellipse candidates, pattern check, tracking, IBVS features."""

from deckland.vision.detector import DeckDetector, DetectorParams

__all__ = ["DeckDetector", "DetectorParams"]
