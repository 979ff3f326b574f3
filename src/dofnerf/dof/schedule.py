"""The training schedule as pure functions of the global step (so a resumed run lands right).

Phase 1 ("pretrain", steps [0, pretrain_steps)): random rays over all training images, no scatter.
Phase 2 ("joint", steps [pretrain_steps, steps)): one patch per step, scatter on. The baseline method
(no DoF) stays in "pretrain" for all steps, as the paper's vanilla NeRF trains on random rays throughout.
"""

from __future__ import annotations

PRETRAIN = "pretrain"
JOINT = "joint"


def phase_at(step: int, pretrain_steps: int, *, dof: bool) -> str:
    """The phase of global step ``step`` (0-based)."""
    if not dof:
        return PRETRAIN
    return PRETRAIN if step < pretrain_steps else JOINT


def joint_step(step: int, pretrain_steps: int) -> int:
    """Index of ``step`` within the joint phase (0 at its first step)."""
    return max(0, step - pretrain_steps)


def lr_at(step: int, *, base_lr: float, decay_steps: int, decay_factor: float) -> float:
    """Exponential decay ``base_lr * decay_factor ** (step / decay_steps)`` (NeRF's schedule).

    The decay counter is the global step: it is not reset at the phase switch (released trainer).
    """
    return float(base_lr) * float(decay_factor) ** (float(step) / float(decay_steps))


def joint_warmup_factor(step: int, pretrain_steps: int, *, warmup_steps: int, dof: bool) -> float:
    """The factor in (0, 1] of a patch step's field rate at ``step``: ``(j + 1) / warmup_steps`` at joint
    step ``j`` below ``warmup_steps``, else 1 (and 1 throughout the pretrain phase, the baseline, or
    ``warmup_steps=0``).

    Why: the pretrain phase fits Adam's second-moment estimates to gradients of random rays over all
    images; one patch of one image gives larger, coherent gradients, so the first joint steps are the
    largest until the second moment follows. The ramp holds them back; the lower joint rate
    (``train.joint_lr``) does the rest (docs/method.md, "The joint phase's field rate").
    """
    if warmup_steps <= 0 or phase_at(step, pretrain_steps, dof=dof) != JOINT:
        return 1.0
    return min(1.0, float(joint_step(step, pretrain_steps) + 1) / float(warmup_steps))


def field_base_lr(step: int, pretrain_steps: int, *, lr: float, joint_lr: float | None, dof: bool,
                  warmup_steps: int = 0, patch_step: bool = True) -> float:
    """Base (undecayed) field learning rate at ``step``.

    A joint step on a patch (``patch_step``) trains at ``joint_lr`` (``lr`` where null) times the warm-up
    factor (:func:`joint_warmup_factor`); every other step at ``lr``: the pretrain phase, the baseline,
    and a joint step on random rays of the in-focus images (``patch_step=False``), whose batch is the
    pretraining's kind (so that with all-in-focus inputs DoF-NeRF's field trains exactly as NeRF's).
    """
    if not patch_step or phase_at(step, pretrain_steps, dof=dof) != JOINT:
        return float(lr)
    warmup = joint_warmup_factor(step, pretrain_steps, warmup_steps=warmup_steps, dof=dof)
    return (float(lr) if joint_lr is None else float(joint_lr)) * warmup
