"""Recording a run as MCAP with standard ROS 2 message types plus the decisions, the project's
``aprebot_msgs/msg/Tick`` (:mod:`aprebot.record.writer`, :mod:`aprebot.record.tick_msg`), reading
recordings back (:mod:`aprebot.record.reader`), and replaying perception and the tree on them
(:mod:`aprebot.record.replay`). Needs ``aprebot[ros]``."""
