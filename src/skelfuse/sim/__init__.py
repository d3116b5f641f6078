"""The ground-truth simulator: motion capture in (:mod:`.bvh`), Kinect-style joints out
(:mod:`.retarget`)."""
