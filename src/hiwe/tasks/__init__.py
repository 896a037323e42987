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
TASKS.add("close_box", "hiwe.tasks.boxes:CloseBox")
TASKS.add("open_box", "hiwe.tasks.boxes:OpenBox")
TASKS.add("open_jar", "hiwe.tasks.jar:OpenJar")
TASKS.add("open_wine", "hiwe.tasks.wine:OpenWine")
TASKS.add("lamp_on", "hiwe.tasks.lamp:LampOn")

__all__ = ["TASKS"]
