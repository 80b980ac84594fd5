"""The survey session's core: the session, its recorder and bag recovery, clocks, the pose
estimate, odometry and kinematics, live aggregates, operator input and the safety rules."""
