"""Live: camera nodes publish Lab Streaming Layer streams, the hub fuses them on a deadline.

- :mod:`.layout`: a stream's channel description (INTERFACES.md "Camera stream") read into
  index arrays, and written for a camera; frames decoded and encoded with it.
- :mod:`.transport`: the small interface the node and hub use (outlets, stream discovery,
  inlets, the clock), so another transport could stand in for LSL.
- :mod:`.lsl`: that interface over ``pylsl``, and the loopback-only configuration.
- :mod:`.node`: ``skelfuse node`` (recordings replayed, a simulated rig, an Azure Kinect).
- :mod:`.recorder`: ``--record OUT.skf``: every camera frame, the tick table and the fused
  output, journalled to disk as they come (readable after a kill), a native file on close.
- :mod:`.replay`: the exact replay of such a recording (``skelfuse fuse`` on it).
- :mod:`.hub`: ``skelfuse live``: discovery, clock mapping, the deadline synchroniser, the
  fuser, and its sinks (fused LSL stream, CSV, WebSocket, recorder), with a status table.

Everything here needs the ``live`` extra (``pip install 'skelfuse[live]'``); the core never
imports it.
"""
