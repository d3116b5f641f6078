"""Sync: which frame of each camera belongs to which output tick."""
