"""cgp for Blender: edit a facial take with libcgp's style learning (Ma, Le, Deng, SCA 2009) where animators
work. A thin layer over the `cgp` package (bundled as a wheel): scene.py moves data between cgp and Blender,
follow.py lets a marker take's face follow its empties and marks edited frames, ops.py holds the operators and the "cgp" N-panel."""

from . import follow, ops


def register():
    ops.register()
    follow.register()


def unregister():
    follow.unregister()
    ops.unregister()
