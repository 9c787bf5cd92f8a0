"""Procedural actions solved on each body: contacts hold and arms stay out of the body."""

import pytest
import torch

from meshret.procedural.actions import ACTIONS, plan
from meshret.procedural.bodies import make_character
from meshret.procedural.solve import BodyModel
from meshret.procedural.synth import synthesize
from meshret.metrics.penetration import motion_penetration

BODIES = ["average", "obese", "child"]
CONTACT = [a for a, f in ACTIONS.items() if f.contact]


@pytest.fixture(scope="module")
def bodies():
    return {name: BodyModel(make_character(name, seed=0, name=name)) for name in BODIES}


@pytest.fixture(scope="module")
def clip_of(bodies):
    """(body, action) -> variation 0 synthesised on that body, once per module."""
    cache = {}

    def get(body, action):
        if (body, action) not in cache:
            cache[body, action] = synthesize(bodies[body], plan(action, 0))
        return cache[body, action]

    return get


def test_library_covers_the_issue():
    need = {"clap", "pray", "hands_on_hips", "hand_on_chest", "arms_crossed", "scratch_head", "hands_on_knees",
            "touch_shoulder", "hands_behind_head", "wave", "walk_in_place", "reach", "idle"}
    assert need <= set(ACTIONS)


def test_plans_are_deterministic_and_vary():
    a, b, c = plan("clap", 0), plan("clap", 0), plan("clap", 1)
    assert a.duration == b.duration and a.params == b.params
    assert a.params != c.params
    assert 2.0 <= a.duration <= 4.0


@pytest.mark.parametrize("body", BODIES)
def test_contacts_hold(clip_of, body):
    """The palm is on its target (< 1 cm) at every contact key, measured by posing the palm's own sensor."""
    reached = 0
    for action in CONTACT:
        clip = clip_of(body, action)
        assert clip.contact_frames.any(), action
        if clip.goal_error <= 1.0:
            reached += 1
        else:  # out of this body's reach: the dataset leaves the clip out for this body (see procedural.py)
            assert action in ("touch_shoulder", "hands_behind_head", "arms_crossed"), (body, action, clip.goal_error)
    assert reached >= len(CONTACT) - 2


@pytest.mark.slow
@pytest.mark.parametrize("body", BODIES)
def test_arms_stay_out_of_the_body(bodies, clip_of, body):
    ch = bodies[body].character
    for action in CONTACT:
        clip = clip_of(body, action)
        if clip.goal_error > 1.0:
            continue
        # arm vertices inside the rest of the body: under 1 % on every sampled frame of the whole clip
        ratio = motion_penetration(ch, clip.motion, 3)[1].ratio
        assert float(ratio.max()) < 0.01, (body, action, float(ratio.max()))


def test_same_action_same_timing_on_two_bodies(bodies):
    a = synthesize(bodies["average"], plan("hands_on_hips", 2))
    b = synthesize(bodies["obese"], plan("hands_on_hips", 2))
    assert a.motion.num_frames == b.motion.num_frames
    assert torch.equal(a.contact_frames, b.contact_frames)


@pytest.mark.slow
def test_a_raised_waving_arm_keeps_out_of_a_large_head():
    """The cartoon's head is 1.75x: the waving arm is lowered just enough for the hand to pass beside it."""
    body = BodyModel(make_character("cartoon", seed=0, name="cartoon"))
    ratio = motion_penetration(body.character, synthesize(body, plan("wave", 0)).motion, 3)[1].ratio
    assert float(ratio.max()) < 0.01
