"""What the ``rules`` planner understands of an instruction: the skill it asks for and the objects it names.

Word lists only (no numbers from the instruction are ever used); :func:`resolve_object` then finds the mentioned
object among the scene description's objects.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hiwe.errors import PlanningError
from hiwe.types import SceneDescription, SceneObject

#: Colour words (RLBench's 20 colours and a few common ones).
COLOURS = frozenset(
    "red maroon lime green blue navy yellow cyan magenta silver gray grey orange olive purple teal azure violet rose "
    "black white pink brown".split()
)

#: word -> the kind of object it names.
NOUNS = {"block": "block", "cube": "block", "brick": "block", "cup": "cup", "mug": "cup", "target": "target"}

PUT_VERBS = frozenset("slide push put place cover move set drop bring shove".split())
#: words that ask for a non-prehensile move (the object is pushed along the table, not carried)
PUSH_VERBS = frozenset("slide sliding push pushing shove shoving nudge".split())
PICK_VERBS = frozenset("pick grasp lift grab raise take hold".split())

_SKILLS_HELP = (
    "pick-and-lift ('pick up / grasp / lift the <colour> block or cup'), "
    "put ('slide / push / put / place the <colour> block onto the target')"
)


@dataclass(frozen=True)
class Mention:
    """An object mentioned in an instruction: its kind (``block``, ``cup``, ``target``) and colour word, if any."""

    kind: str
    colour: str | None
    word: str

    def __str__(self) -> str:
        return f"{self.colour} {self.word}" if self.colour else self.word


@dataclass(frozen=True)
class Intent:
    """What :func:`parse_instruction` understood.

    Attributes:
        skill: ``"pick_and_lift"`` or ``"put"``.
        obj: the object to move.
        target: where to put it (``put`` only), else None.
        pushing: the instruction asks to push or slide it (a word of :data:`PUSH_VERBS`).
    """

    skill: str
    obj: Mention
    target: Mention | None
    pushing: bool = False


def mentions(words: list[str]) -> list[Mention]:
    """The objects that lower-case ``words`` mention: each noun of :data:`NOUNS`, with the colour word before it."""
    out = []
    for i, w in enumerate(words):
        if w in NOUNS:
            colour = words[i - 1] if i > 0 and words[i - 1] in COLOURS else None
            out.append(Mention(NOUNS[w], colour, w))
    return out


def parse_instruction(instruction: str) -> Intent:
    """Map an instruction to a skill and the objects it names.

    ``put`` needs a put-like verb (slide, push, put, place, cover, move, ...), a block or cup, and a target;
    ``pick_and_lift`` needs a pick-like verb (pick, grasp, lift, ...) and a block or cup (a "target" it lifts *to*
    is ignored: lifting is the task). Numbers and anything else in the instruction are ignored.

    Raises:
        PlanningError: no skill fits; the message lists what was understood.
    """
    words = re.findall(r"[a-z]+", instruction.lower())
    found = mentions(words)
    movable = next((m for m in found if m.kind in ("block", "cup")), None)
    target = next((m for m in found if m.kind == "target"), None)
    put_verbs = sorted(set(words) & PUT_VERBS)
    pick_verbs = sorted(set(words) & PICK_VERBS)
    if movable is not None and target is not None and put_verbs:
        return Intent("put", movable, target, pushing=bool(set(words) & PUSH_VERBS))
    if movable is not None and pick_verbs:
        return Intent("pick_and_lift", movable, None)
    raise PlanningError(
        f"rules planner: cannot map the instruction {instruction!r} to a skill (understood: actions "
        f"{put_verbs + pick_verbs or 'none'}, objects {[str(m) for m in found] or 'none'}); it knows "
        f"{_SKILLS_HELP}"
    )


def name_words(name: str) -> list[str]:
    """Lower-case words of an object name."""
    return re.findall(r"[a-z]+", name.lower())


def resolve_object(mention: Mention, scene: SceneDescription) -> SceneObject:
    """The scene object a mention refers to.

    An object matches when its name holds a word of the mention's kind (``block`` also matches ``cube``...). With a
    colour, the one matching object of that colour is taken, or else the one matching object with no colour in its
    name. Without a colour, exactly one object may match.

    Raises:
        PlanningError: none or several objects match; the message lists the scene's objects.
    """
    known = ", ".join(repr(o.name) for o in scene.objects) or "none"
    cands = [o for o in scene.objects if any(NOUNS.get(w) == mention.kind for w in name_words(o.name))]
    if mention.colour is not None:
        exact = [o for o in cands if mention.colour in name_words(o.name)]
        if not exact:
            exact = [o for o in cands if not set(name_words(o.name)) & COLOURS]
        cands = exact
    if len(cands) == 1:
        return cands[0]
    if not cands:
        raise PlanningError(
            f"rules planner: the instruction names the {mention}, but no scene object is it; objects: {known}"
        )
    raise PlanningError(
        f"rules planner: the instruction's {mention!s} could be any of {[o.name for o in cands]}; name it by colour"
    )
