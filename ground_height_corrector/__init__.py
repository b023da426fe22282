"""Ground-height correction for biped walking over imperfectly perceived terrain.

The numerical core (``model``, ``optimize``, ``solver``) and the node's parts
(``checks``, ``runtime``) import no ROS; ``ros`` and ``node`` adapt them to ROS 2.
"""

__version__ = '0.1.0'
