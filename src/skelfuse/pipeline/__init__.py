"""Whole runs over files: one recording (:mod:`.offline`, what ``skelfuse fuse`` runs) and
whole datasets of takes (:mod:`skelfuse.batch` builds on it)."""
