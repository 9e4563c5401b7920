"""The synthetic stereo performer: a real face photo lifted into a textured 3D head, animated by
known ARKit weights and head moves, rendered through two virtual cameras with real intrinsics,
distortion and baseline, and delivered with the exact ground truth of every frame.

The default input of ``ez3d up`` (:class:`.source.PerformerSource`), ``ez3d performer`` (takes on
disk) and the truth the accuracy tests measure against. See docs/performer.md.
"""
