"""Data shipped with skelfuse: a motion capture sample (see README.md)."""
