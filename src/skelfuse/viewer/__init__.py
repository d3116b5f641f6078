"""The browser viewer (``skelfuse view``, ``skelfuse live --viewer``): every camera's
skeletons and the fused people in 3D, live tuning of the running fusion, playback of
recordings.

- :mod:`~skelfuse.viewer.playback`: a recording fused as it is watched (no viewer library);
- :mod:`~skelfuse.viewer.tuning`: what each tuning control changes in the configuration;
- :mod:`~skelfuse.viewer.scene`: the 3D scene (batched joints and bones, frusta, floor);
- :mod:`~skelfuse.viewer.panels`: the panels (status, cameras, tuning, playback, view);
- :mod:`~skelfuse.viewer.app`: the viewers of a running hub and of a recording.

Only :mod:`~skelfuse.viewer.app` and the modules it draws with need viser (the ``viewer``
extra); it is imported when a viewer is made, never at start-up.
"""
