"""``skelfuse config``."""

from __future__ import annotations

import argparse

from .common import EXIT_OK


def run(args: argparse.Namespace) -> int:
    from ..fusion.config_file import defaults_toml, load_config

    print(defaults_toml(None if args.defaults else load_config(args.file)))
    return EXIT_OK

