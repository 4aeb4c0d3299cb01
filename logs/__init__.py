"""Recordings: the MCAP recorder, the reader (also of files cut short), replay and report."""

from logs.reader import Recorded, Recording, read_recording
from logs.recorder import Recorder

__all__ = ["Recorder", "Recording", "Recorded", "read_recording"]
