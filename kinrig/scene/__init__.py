"""What is shown, for the live viewer, the offscreen renderer and ``export`` alike.

Loading: :mod:`~kinrig.scene.character` (bundle or MODEL.xml → model, rig, weights), with
:mod:`~kinrig.scene.handles` (``--handles``), :mod:`~kinrig.scene.weights_cache` (bone-heat weights cached) and
:mod:`~kinrig.scene.stage` (the shown model: upright, backdrop, display skin, vertex-handle targets).
Per frame: :mod:`~kinrig.scene.session` (targets → IK → pose → skinning), :mod:`~kinrig.scene.display` (skin
vertices and skeleton style into the model). Motion: :mod:`~kinrig.scene.script` (animation scripts),
:mod:`~kinrig.scene.playback` (a clock over a clip).
"""
