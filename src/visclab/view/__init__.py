"""Episodes in Rerun: the one view definition, the 3D scene, saved recordings, viewers.

``visclab view`` (:mod:`~visclab.view.commands`) turns logs into recordings
(:mod:`~visclab.view.recordings`) laid out by :mod:`~visclab.view.blueprint`, with the
arm and camera drawn by :mod:`~visclab.view.scene`, shown in a viewer process that
:mod:`~visclab.view.viewer` starts. The live view while recording uses the same definition.
"""
