"""The notes' 2-DOF vertical hopper with pitch control (notes §2, §4.1; docs/models.md).

A body of mass ``m`` and pitch inertia ``I`` about its centre of mass (COM) hops on a
massless vertical leg. At touchdown the foot is placed a horizontal distance Δx
ahead of the COM and held through stance. The vertical leg force F(t) acts at the
foot, so

    stance:  m ÿ = F(t) − m g,    θ̈ = −F(t) Δx / I          (notes eq. 8)
    flight:  m ÿ = −m g,          θ̈ = 0.

Sign convention (the notes give only eq. 8): x forward, y up, and θ is the body
pitch measured *clockwise* (θ > 0 pitches the body forward, "nose down"). An upward
force at a foot ahead of the COM (Δx > 0) then gives a backward (counter-clockwise)
moment, θ̈ = −F Δx / I, so the proportional law Δx = kp θ with kp > 0 puts the foot
where the body is falling. The recorded foot is at x = x_COM + Δx.

Section: liftoff, the start of flight (notes §2.2.1). Action: the foot placement Δx
[m] (continuous control: the constant offset u of Δx(t) = u + kp θ + kd θ̇).

How the code is organised
-------------------------
``Hopper(params)`` returns the class of ``params.vertical`` and ``params.pitch_control``;
every class is a subclass of :class:`Hopper`, so ``isinstance(model, Hopper)`` holds.

==========================  ======================  =================================
class                       vertical, pitch         module (what it holds)
==========================  ======================  =================================
:class:`Hopper`             (shared base)           ``_hopper_base``: HopperParams,
                                                    input checks, energy, results
:class:`ImpulseHopper`      impulse, both           ``_hopper_impulse``: the affine
                                                    pitch map, closed form
:class:`SpringHopper`       spring, discrete        ``_hopper_spring``: the vertical
                                                    motion in closed form
:class:`SpringHopperContinuous` spring, continuous  ``_hopper_spring``, with the
                                                    Magnus pitch integrator
(compiled pitch kernels)    shared                  ``_hopper_pitch``: matrix
                                                    exponentials, Magnus steps
==========================  ======================  =================================

Compiled kernels return named tuples (``SpringRow``, ``SpringVertical``,
``PitchPhase``, ...). Each model offers ``stride`` and ``stride_batch`` (N strides in
one parallel compiled call, rows bit-identical to ``stride``), ``nominal_state`` and,
where the closed forms give it exactly, ``linearize`` (impulse mode, and spring mode
with discrete control). See the modules for the physics of each vertical model, the
failure events and the pitch integrator.
"""
from __future__ import annotations

from slip_envs.models._hopper_base import PITCH_CONTROLS, VERTICAL_MODES, Hopper, HopperParams
from slip_envs.models._hopper_impulse import ImpulseHopper
from slip_envs.models._hopper_spring import (
    COLLAPSE_FRACTION,
    STANCE_CAP_DAMPED_PERIODS,
    SpringHopper,
    SpringHopperContinuous,
)

__all__ = [
    "COLLAPSE_FRACTION",
    "Hopper",
    "HopperParams",
    "ImpulseHopper",
    "PITCH_CONTROLS",
    "STANCE_CAP_DAMPED_PERIODS",
    "SpringHopper",
    "SpringHopperContinuous",
    "VERTICAL_MODES",
]
