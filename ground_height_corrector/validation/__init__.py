"""Independent check of the three-mass model on a planar multibody biped (MuJoCo).

Optional extra (``pip install .[validation]``): only this package imports
``mujoco``, and the ROS node never imports this package. ``multibody`` builds the
MJCF from ``config/multibody.yaml``, ``controller`` holds the IK, servos and
stabiliser, ``run`` walks the paper's ground-change scenario and returns the same
raw indicators as ``model.scenario``, ``compare`` and ``cli`` make the Fig. 9
comparison.
"""
