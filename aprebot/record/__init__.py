"""Recording a run as MCAP with standard ROS 2 message types plus the decisions
(:mod:`aprebot.record.writer`), reading recordings back (:mod:`aprebot.record.reader`), and
replaying perception and the tree on them (:mod:`aprebot.record.replay`). Needs ``aprebot[ros]``."""
