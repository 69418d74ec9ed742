"""Watching a run while it goes: snapshots of the loop, a UDP stream, a web page and its API."""
