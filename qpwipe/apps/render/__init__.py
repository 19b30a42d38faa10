"""Seeing a run after it: the mp4 video (:mod:`~qpwipe.apps.render.video`, drawn by
:mod:`~qpwipe.apps.render.video_scene` through headless OpenGL, :mod:`~qpwipe.apps.render.gl`),
the Rerun recording (:mod:`~qpwipe.apps.render.rerun_export`), both from a run folder read back
(:mod:`~qpwipe.apps.render.run_record`), and :func:`~qpwipe.apps.render.replay.render_outputs`,
which the wipe job and ``qpwipe replay`` call. Nothing here runs inside the 1 kHz loop."""
