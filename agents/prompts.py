"""Every prompt the agent sends, in one place (paper §IV and EUC, REFERENCE §1–2).

Choices are formatted as ``A. <choice>`` lines; choices may contain any character
(apostrophes included), unlike EUC's parser.
"""

from __future__ import annotations

from collections.abc import Sequence

from commcp_runtime.config.sections import RELEVANCE_PROMPTS
from commcp_runtime.schema import LETTERS, ObjectInfo, QuestionSpec

PERCEIVE = (
    "Consider the indoor scenario, analyze the provided image and list all the objects you "
    "observe. Provide the name of each object along with its color, separated by a comma."
)
ANSWER_SUFFIX = "Answer with the option's letter from the given choices directly."
ONE_LETTER_SYSTEM = "You should only output one letter."


def describe_objects(objects: Sequence[ObjectInfo]) -> str:
    """The detected objects as text (what a text-only model sees instead of the image).

    Only what a detector gives: the category and where it stands. Colour, state and room
    are what the questions ask, so they never enter a prompt."""
    if not objects:
        return "nothing recognisable"
    return ", ".join(f"a {o.category} at ({o.position[0]:.1f}, {o.position[1]:.1f})" for o in objects)


def scene_preamble(objects: Sequence[ObjectInfo]) -> str:
    return f"In the current view you see: {describe_objects(objects)}."


def choices_block(question: QuestionSpec) -> str:
    return "\n".join(f"{letter}. {choice}" for letter, choice in zip(LETTERS, question.choices, strict=False))


def answer_prompt(question: QuestionSpec, objects: Sequence[ObjectInfo]) -> str:
    return f"{scene_preamble(objects)}\nQuestion: {question.text}\n{choices_block(question)}\n{ANSWER_SUFFIX}"


def view_relevance_prompt(question: QuestionSpec, objects: Sequence[ObjectInfo]) -> str:
    return (
        f"{scene_preamble(objects)}\nConsider the question: '{question.text}'. Are you confident "
        "about answering the question given the current view? Answer Yes or No."
    )


def explore_worth_prompt(question: QuestionSpec, objects: Sequence[ObjectInfo]) -> str:
    return (
        f"{scene_preamble(objects)}\nConsider the question: '{question.text}'. Is there any direction "
        "shown in the image worth exploring? Answer Yes or No."
    )


def direction_prompt(question: QuestionSpec, objects: Sequence[ObjectInfo], letters: Sequence[str]) -> str:
    shown = ", ".join(letters)
    return (
        f"{scene_preamble(objects)} The image is marked with the letters {shown} at places you could "
        f"go.\nConsider the question: '{question.text}', and you should explore the environment to "
        f"answer it. Which direction (black letters on the image) would you explore? Answer with one "
        f"of {shown}."
    )


def relevance_system(request: str) -> str:
    return (
        f"As a robot in a house, your partner is looking for {request} and you can inform them "
        "about what you have observed."
    )


def relevance_user(observed: str, request: str) -> str:
    return (
        f"You observe {observed}. Your partner wants to find {request}. Since you and your partner are "
        f"not in different locations, evaluate whether it is worth it for your partner to travel to your "
        f"position to find {request}.\nYou have four options: A (Yes. Because {request} and {observed} are "
        f"same, and you might directly find {request}). B (Yes. They are highly relevant. This means "
        f"{request} should be close to {observed}). C (No. They are not strongly related). D (No. "
        f"{observed} is a common feature).\nFor option A, consider if {observed} and {request} are the "
        f"same things. For option B, consider where {request} is most likely to be found. Then evaluate "
        f"if {observed} is likely to appear in that location as well. For options C and D, since you and "
        f"your partner are not in the same position, assess if {observed} is worth passing by. Option D "
        f"implies that {observed} is just a common feature in the house. Now provide your analysis."
    )


def relevance_choice_user(observed: str, request: str, analysis: str, order: str = "paper") -> str:
    """The relevance choice prompt (one letter A-D).

    ``paper``: the paper's template, which names the observed object first. ``request-first``
    (a deviation, docs/architecture.md): the same sentences reordered so that the part a
    step's prompts share comes first (the partner's request and the options that do not
    name the object), then the observed object and what names it; prefix KV reuse then
    covers most of the prompt. The model's probabilities differ between the two orders, so
    each needs its own calibration."""
    observe = f"Your observe {observed} now."
    request_part = (
        f"Your partner wants to find {request}. Since you are in different locations, you need "
        f"to assess if it's worthwhile for your partner to come for {request}. You have four "
        "options: A, B, C, D."
    )
    shared_options = "B: they are highly relevant. C: not strongly related. D: a common feature."
    option_a = f"A: {observed} and {request} are the same."
    own = f"Here is your previous analysis: {analysis}." if analysis else ""
    if order == "request-first":
        parts = [request_part, *([] if analysis else [shared_options]), observe, own or option_a]
    elif order == "paper":
        parts = [observe, request_part, own or f"{option_a} {shared_options}"]
    else:
        raise ValueError(f"relevance prompt order {order!r}: one of {', '.join(RELEVANCE_PROMPTS)}")
    return " ".join(parts) + " " + ONE_LETTER_SYSTEM


def message_text(relevant: Sequence[str], target: str, possible: Sequence[str], position: tuple[float, float]) -> str:
    """The paper's message template (§IV-B), each object category named once ("plate,
    plate" is "plate": the message's structured fields keep every object)."""
    rel = ", ".join(dict.fromkeys(relevant)) if relevant else "nothing"
    pos = ", ".join(dict.fromkeys(possible)) if possible else "nothing"
    return (
        f"I see {rel} that may be relevant to your target {target}, and {pos} may be your target "
        f"at ({position[0]:.1f}, {position[1]:.1f})."
    )
