"""Held-out paraphrases of the task suite's instructions: the pointing data's ``test_phrasing`` split asks each task
with one of these (:mod:`hiwe.perception.lite.data`), written apart from the tasks' own instruction variants."""

from __future__ import annotations

#: Held-out paraphrases of each task's instructions: the same objects in other words (``{color}`` as the task's).
HELDOUT_INSTRUCTIONS: dict[str, tuple[str, ...]] = {
    "close_box": ("put the lid back down on the box", "lower the lid of the box until it is closed",
                  "fold the box lid down so the box ends up closed"),
    "insert_block": ("press the sticking-out block back into the jenga stack",
                     "nudge the protruding jenga piece back inside the tower",
                     "return the block poking out of the jenga tower to its place"),
    "lamp_on": ("switch the lamp on", "push the button so that the lamp lights up",
                "get the light to come on by pressing its button"),
    "open_box": ("lift the lid of the box up", "swing the box lid open", "raise the lid so that the box is open"),
    "open_jar": ("take the lid off the {color} jar", "twist the lid off the {color} jar",
                 "get the {color} jar open by removing its lid"),
    "open_wine": ("take the cap off the wine bottle", "twist the cap off the bottle of wine",
                  "uncap the wine bottle by unscrewing its cap"),
    "pick_and_lift": ("raise the red block up to the target",
                      "take hold of the red block and bring it up to the target",
                      "pick the red block off the table and hold it at the target"),
    "pickup_cup": ("take the red cup off the table", "grab the red cup and raise it up",
                   "raise the red cup off the table"),
    "play_jenga": ("pull the protruding block out of the jenga tower without knocking it over",
                   "carefully remove the block sticking out of the jenga tower",
                   "extract the jutting jenga block while keeping the tower standing"),
    "push_block": ("push the block over onto the target", "nudge the block until it covers the target",
                   "move the block across the table onto the target by pushing it"),
    "put_block": ("push the block over onto the target", "nudge the block until it covers the target",
                  "move the block across the table onto the target by pushing it"),
    "put_knife": ("set the knife down on the chopping board",
                  "take the knife from the knife block and lay it on the chopping board",
                  "lay the knife onto the chopping board"),
    "sort_mustard": ("place the mustard bottle into the container",
                     "move the yellow mustard bottle into the red container",
                     "get the mustard bottle into the container"),
    "take_umbrella": ("pull the umbrella out of its stand", "lift the umbrella free of the umbrella stand",
                      "take the umbrella from the stand"),
}


__all__ = ["HELDOUT_INSTRUCTIONS"]
