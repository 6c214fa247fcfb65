"""Peer methods run on the same scenarios as the IBVS mission."""
