"""The world model the agent builds from its sensors: what a real robot has (RGB-D frames, camera calibration, its
own joint state and its own kinematic and collision model), never the simulator's scene."""
