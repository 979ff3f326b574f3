"""The scatter cost probe's schedule: where it runs and how many paired repeats a joint phase carries."""

from dofnerf.train.timing import PROBE_FRACTIONS, PROBE_REPEATS, probe_repeats, probe_steps


def test_probe_steps_lie_in_the_joint_phase():
    assert probe_steps(1000, 500) == {550, 650, 750, 850, 950}
    assert all(6 <= s < 12 for s in probe_steps(12, 6))


def test_probe_repeats_never_outnumber_the_joint_steps():
    per_repeat = 2 * len(PROBE_FRACTIONS)  # a with- and a without-scatter pass at each probe step
    assert probe_repeats(1000, 500) == PROBE_REPEATS == 7
    assert probe_repeats(6 + 70, 6) == 7 and probe_repeats(6 + 69, 6) == 6
    assert probe_repeats(12, 6) == 1  # a smoke run: at least one pair
    assert probe_repeats(6, 6) == 1 and probe_repeats(5, 6) == 1  # no joint phase: never zero
    for joint in range(per_repeat, 200):
        assert probe_repeats(joint, 0) * per_repeat <= joint
