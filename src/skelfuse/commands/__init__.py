"""The command line: :mod:`~skelfuse.commands.main` parses and dispatches, and each command
(``fuse``, ``calibrate``, ``simulate``, ``demo``, ``eval``, ``info``, ``convert``,
``config``) is its own module with a ``run(args)`` function."""
