"""Ground-height correction for biped walking over imperfectly perceived terrain.

The numerical core (``model``, ``optimize``, ``solver``) imports no ROS; ``node``
adapts it to ROS 2 topics.
"""

__version__ = '0.1.0'
