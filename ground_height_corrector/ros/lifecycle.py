"""The managed node's transitions: what each one may raise, and the entities cleanup releases.

The node is an ``rclpy.lifecycle.LifecycleNode``. Its transition callbacks hand their
work to :meth:`Lifecycle.run`, which turns the outcome into the transition's result:
a :class:`TransitionFailure` (the reason is the message: a bad topic name, a warm-up
that failed, ...) is FAILURE, any other exception ERROR (rclpy then runs the error
transition, which releases everything and returns to unconfigured); both are
logged with the reason. rclpy itself would swallow the exception without a word.

Entities. Every publisher, subscription, timer, client and service the node creates
during configure is destroyed by cleanup (and by shutdown and the error
transition) without a list kept by hand: :meth:`Lifecycle.mark` notes the node's
entities before configure, :meth:`Lifecycle.release_entities` destroys the ones
created since, newest first. So a new input or output is one ``create_*`` call in
the node's configure step. Outputs that must be silent while inactive are lifecycle
publishers (``create_lifecycle_publisher``: enabled by activate, disabled by
deactivate); a subscription whose callback must not act while inactive checks
:attr:`Lifecycle.active`.

``autostart`` (``node.autostart``) runs configure and activate from the
constructor and raises the failing transition's exception there, so a node that
cannot start fails as it always did: one FATAL line from ``main``.
"""

from __future__ import annotations

from typing import Callable

from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecyclePublisher, TransitionCallbackReturn

# Counters of the managed node, listed in the diagnostics from the start.
COUNTERS = ('inactive_estimates', 'dropped_at_deactivate')

# Entity lists of rclpy's Node and how each kind is destroyed.
_ENTITY_KINDS = (('timers', 'destroy_timer'), ('subscriptions', 'destroy_subscription'),
                 ('publishers', 'destroy_publisher'), ('clients', 'destroy_client'),
                 ('services', 'destroy_service'))


class TransitionFailure(Exception):
    """A transition cannot be done for a reason the message states (result FAILURE)."""


class Lifecycle:
    """Runs the node's transition steps and owns what they create.

    ``log_error(text)`` reports a failed transition. ``active`` is True between a
    successful activate and the next deactivate (or cleanup, shutdown, error).
    """

    def __init__(self, node, log_error: Callable[[str], None]):
        self._node = node
        self._log_error = log_error
        self._before: dict[str, set[int]] | None = None
        self.active = False
        self.autostarting = False
        self.error: BaseException | None = None    # of the last failed transition

    # -- transitions ----------------------------------------------------------------------
    def run(self, transition: str, step: Callable[[], None],
            undo: Callable[[], None] | None = None) -> TransitionCallbackReturn:
        """Run one transition's ``step``; SUCCESS, FAILURE or ERROR, the reason logged.

        ``undo`` runs if the step fails (a failed configure leaves nothing behind).
        """
        self.error = None
        try:
            step()
        except TransitionFailure as exc:
            return self._failed(exc, TransitionCallbackReturn.FAILURE,
                                f'{transition} failed: {exc}', undo)
        except ExternalShutdownException as exc:
            return self._failed(exc, TransitionCallbackReturn.ERROR,
                                f'{transition} interrupted: the process is shutting down', undo)
        except Exception as exc:  # noqa: BLE001 - any fault becomes the ERROR result
            return self._failed(exc, TransitionCallbackReturn.ERROR,
                                f'{transition} failed: {type(exc).__name__}: {exc}', undo)
        return TransitionCallbackReturn.SUCCESS

    def _failed(self, exc: BaseException, result, text: str, undo):
        self.error = exc
        if not self.autostarting:      # autostart: the constructor raises it, main logs it
            self._log_error(text)
        if undo is not None:
            undo()
        return result

    def autostart(self) -> None:
        """Configure and activate now; raise the exception of a transition that failed."""
        self.autostarting = True
        try:
            for name, trigger in (('configure', self._node.trigger_configure),
                                  ('activate', self._node.trigger_activate)):
                if trigger() != TransitionCallbackReturn.SUCCESS:
                    raise self.error or TransitionFailure(f'{name} failed')
        finally:
            self.autostarting = False

    # -- entities -------------------------------------------------------------------------
    def _entities(self) -> dict[str, list]:
        return {kind: list(getattr(self._node, kind)) for kind, _ in _ENTITY_KINDS}

    def mark(self) -> None:
        """Note the node's entities before configure creates its own."""
        self._before = {kind: {id(e) for e in entities}
                        for kind, entities in self._entities().items()}

    def release_entities(self) -> int:
        """Destroy every entity created since :meth:`mark`, newest first; return how many."""
        if self._before is None:
            return 0
        released = 0
        for kind, destroy in _ENTITY_KINDS:
            for entity in reversed(self._entities()[kind]):
                if id(entity) in self._before[kind]:
                    continue
                if isinstance(entity, LifecyclePublisher):
                    self._node.destroy_lifecycle_publisher(entity)
                else:
                    getattr(self._node, destroy)(entity)
                released += 1
        self._before = None
        return released
