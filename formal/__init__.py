"""Formal proofs of the IC's safety invariants: property wrappers of the gateware blocks
(:mod:`formal.properties`), proven by k-induction with yosys-smtbmc and z3
(:mod:`formal.prover`), and deliberately broken copies of the blocks that each proof must
reject (:mod:`formal.mutation`).

:func:`proofs` lists the proofs of an IC plan; ``motion-ic prove`` runs them.
"""

from .mutation import mutant
from .properties import (FaultProperties, PWMProperties, QEPProperties, TripProperties,
                         WatchdogProperties, Wrapper)
from .prover import ProofError, ProofResult, ProverMissing, prove


__all__ = ["proofs", "prove", "mutant", "ProofResult", "ProofError", "ProverMissing",
           "Wrapper", "PWMProperties", "QEPProperties", "FaultProperties", "TripProperties",
           "WatchdogProperties"]


def proofs(plan):
    """The property wrappers that prove the safety invariants of the IC of ``plan``
    (a :class:`description.plan.ICPlan`): its PWM, QEP, fault register, axis trip and
    watchdog."""
    return [PWMProperties(plan.axis.pwm), QEPProperties(plan.axis.qep), FaultProperties(),
            TripProperties(plan.axis), WatchdogProperties()]
