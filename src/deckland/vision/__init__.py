"""Deck detection on pixels: ellipse candidates, pattern check, tracking, IBVS features."""

from deckland.vision.detector import DeckDetector, DetectorParams
from deckland.vision.tracker import DeckTracker, SearchMode

__all__ = ["DeckDetector", "DeckTracker", "DetectorParams", "SearchMode"]
