"""The frame-by-frame operator skeleton shared by Export Passes and Render Lines.

An operator using :class:`FrameJob` defines ``_prepare(context)`` (checks
everything, sets ``self._frames``; raises ValueError / OSError on bad
input), ``_step(context)`` (one frame; returns whether more remain),
``_finish(context, cancelled=False)`` and ``_fail(context, exc)``. From the
interface it runs modally, one frame per timer tick, with a progress bar, and
Esc stops it after the current frame; from scripts ``execute`` runs all
frames at once.
"""


class FrameJob:
    _timer = None
    #: Progress steps per frame (an operator with stages sets more and calls _progress).
    STAGES = 1

    def _progress(self, context, frame_index, stage=0):
        context.window_manager.progress_update(frame_index * self.STAGES + stage)

    def execute(self, context):
        try:
            self._prepare(context)
        except (ValueError, OSError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        context.window_manager.progress_begin(0, len(self._frames) * self.STAGES)
        try:
            while self._step(context):
                pass
        except (ValueError, OSError, RuntimeError) as exc:
            return self._fail(context, exc)
        self._finish(context)
        return {'FINISHED'}

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            self._prepare(context)
        except (ValueError, OSError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        wm = context.window_manager
        wm.progress_begin(0, len(self._frames) * self.STAGES)
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC':
            self._stop_timer(context)
            self._finish(context, cancelled=True)
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        try:
            more = self._step(context)
        except (ValueError, OSError, RuntimeError) as exc:
            self._stop_timer(context)
            return self._fail(context, exc)
        if more:
            return {'RUNNING_MODAL'}
        self._stop_timer(context)
        self._finish(context)
        return {'FINISHED'}

    def _stop_timer(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
