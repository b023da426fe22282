#!/bin/sh
# The closed loop with the robot state the node builds from odometry and IMU
# (node.robot_state_source: odometry_imu; policy corrected_bridge) beside the closed loop
# with the state the robot reports (corrected), paired seed by seed, on seeds no
# configuration was tuned on.
# Run from the repository root: sh doc/state_bridge/run.sh
set -e
out=doc/state_bridge
ghc=ground-height-corrector
$ghc evaluate --setting hard,default --seed 7000:7030 --steps 300 --jobs 2 --quiet \
    --policies corrected,corrected_bridge --baseline corrected --json $out/report_7000.json
