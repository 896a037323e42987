"""Task-family skills of the scripted ``rules`` planner, registered in :data:`hiwe.planning.rules.RULE_SKILLS`."""
