"""The robot side: the same perception and policies driving a real SSL robot from a Jetson.

- ``run_on_robot.py`` / ``cli.py``: the program (``ssl-blackout run``), also ``--sim`` and ``--replay``;
- ``runner.py``: the loop (capture -> pipeline -> observation -> policy -> command), start gating, recording;
- ``watchdog.py``: the safety gate that stops the robot on stalls, exceptions, a silent robot and signals;
- ``links.py`` + ``robot_link.proto``: UDP / serial / dry-run links to the robot's microcontroller;
- ``camera_source.py``: V4L2, GStreamer, video file, image folder and simulator frame sources;
- ``config.py`` + ``robot.example.toml``: the validated configuration file;
- ``sim_peer.py``: the simulator behind the same link and a loopback camera stream (needs the simulator).

Only ``sim_peer`` imports simulator packages; see docs/jetson.md.
"""
