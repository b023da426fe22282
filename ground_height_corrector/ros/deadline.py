"""The deadline timer: one steady-clock timer pointed at the earliest open deadline.

The dispatcher says when the earliest deadline of a waiting estimate changes
(``schedule``); the timer then fires at that deadline and the node publishes the
fallback of every estimate still waiting (``Dispatcher.answer_overdue``).
"""

from __future__ import annotations

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup


class DeadlineTimer:
    """The node's deadline timer (created at configure, dropped at cleanup)."""

    def __init__(self, node):
        self.node = node
        self.timer = None

    def create(self, callback, clock) -> None:
        """Create the (cancelled) timer on ``clock``, in a callback group of its own."""
        self.timer = self.node.create_timer(1.0, callback, clock=clock, autostart=False,
                                            callback_group=MutuallyExclusiveCallbackGroup())

    def schedule(self, deadline: float | None) -> None:
        """Point the timer at the earliest open deadline (None: cancel it)."""
        timer = self.timer
        if timer is None:
            return
        if deadline is None:
            timer.cancel()
            return
        timer.timer_period_ns = int(max(1e-4, deadline - self.node.dispatcher.clock()) * 1e9)
        timer.reset()
        executor = self.node.executor
        if executor is not None:
            executor.wake()      # a multi-threaded executor may be waiting on the old timeout
