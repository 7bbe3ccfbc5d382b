"""The live viewer and the offscreen animation renderer (``kinrig view``, ``kinrig render``).

Loading: :mod:`~kinrig.viewer.character` (bundle or MODEL.xml → model, rig, weights), with
:mod:`~kinrig.viewer.handles` (``--handles``), :mod:`~kinrig.viewer.weights_cache` (bone-heat weights cached)
and :mod:`~kinrig.viewer.stage` (the shown model: upright, backdrop, display skin, vertex-handle targets).
Per frame: :mod:`~kinrig.viewer.session` (targets → IK → pose → skinning), :mod:`~kinrig.viewer.scene` (skin
vertices and skeleton style into the model). Interactive: :mod:`~kinrig.viewer.app` (the display loop),
:mod:`~kinrig.viewer.threads` (pose worker, overlay writer), :mod:`~kinrig.viewer.picking`,
:mod:`~kinrig.viewer.keys`, :mod:`~kinrig.viewer.rates`. Offscreen: :mod:`~kinrig.viewer.render`, playing
:mod:`~kinrig.viewer.script`'s animation scripts.
"""
