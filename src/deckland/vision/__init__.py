"""Deck detection on pixels: ellipse candidates, pattern check, tracking, IBVS features."""
