"""Subscriptions without QoS event handlers, for nodes in a multi-threaded executor.

rclpy gives every subscription default event handlers (requested incompatible
QoS, incompatible type): waitables in the subscription's callback group. With
Fast DDS such an event waits on the DataReader's status condition, which stays
triggered while a message has not been taken. A ``MultiThreadedExecutor`` takes
the message only once a pool thread has started the callback; until then the
subscription is out of the wait set but its events are not, so ``rcl_wait``
returns at once with nothing ready and the spin thread loops (re-submitting the
queued callback each turn, rclpy/executors.py), letting go of the GIL for about
a microsecond per turn. Each release wakes the pool thread that waits for the
GIL, which then starts its 5 ms forced-switch wait again: it gets the GIL only
by winning a race. Measured here: 0.1-0.7 s from publish to callback, for
every node in that executor. Without the handlers ``rcl_wait`` blocks and the
pool thread starts the callback at once. The single-threaded executor takes the
message before it waits again and is not affected.
"""

from __future__ import annotations

from rclpy.event_handler import SubscriptionEventCallbacks


def no_event_handlers() -> SubscriptionEventCallbacks:
    """Return event callbacks that create no QoS event handlers for a subscription.

    Pass as ``event_callbacks=`` to ``create_subscription``. What is lost are the
    default log lines about a publisher with incompatible QoS or type on the topic.
    """
    return SubscriptionEventCallbacks(use_default_callbacks=False)
