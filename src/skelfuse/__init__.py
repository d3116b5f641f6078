"""skelfuse: fuse the skeletons of several depth cameras into one skeleton per person.

Imports stay light so ``skelfuse --help`` is instant; stages are imported where used::

    from skelfuse.io import read_recording
    recording = read_recording(["master=01_master/positions_3d.csv", "sub=01_sub/positions_3d.csv"])
"""

__version__ = "0.1.0"
