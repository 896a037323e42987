"""Behaviour cloning from demonstrations: a keyframe policy (RVT-2-like, CPU-sized; :mod:`hiwe.bc.model`) over
orthographic views of the fused RGB-D cloud (:mod:`hiwe.bc.views`), trained by ``hiwe train bc``
(:mod:`hiwe.bc.train`) and run by ``--policy bc`` (:mod:`hiwe.bc.policy`)."""
