"""Tasks: the registry of benchmark tasks (lazily imported)."""

from hiwe.registry import Registry

TASKS = Registry("task")
TASKS.add("pick_and_lift", "hiwe.tasks.pick_and_lift:PickAndLift")
TASKS.add("put_block", "hiwe.tasks.put_block:PutBlock")
TASKS.add("push_block", "hiwe.tasks.put_block:PushBlock")
TASKS.add("play_jenga", "hiwe.tasks.jenga:PlayJenga")
TASKS.add("insert_block", "hiwe.tasks.jenga:InsertBlock")
TASKS.add("take_umbrella", "hiwe.tasks.umbrella:TakeUmbrella")
TASKS.add("put_knife", "hiwe.tasks.knife:PutKnife")
TASKS.add("sort_mustard", "hiwe.tasks.mustard:SortMustard")
TASKS.add("pickup_cup", "hiwe.tasks.cup:PickupCup")

__all__ = ["TASKS"]
