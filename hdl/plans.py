"""How a block stands on its plan (:mod:`description.plan`): it takes one, or builds one from
the same keyword parameters, and reads every derived fact from it."""

from description.plan import (AxisPlan, ICPlan, LoopPlan, PWMPlan, QEPPlan, SpeedPlan,
                              TimerPlan)


__all__ = ["plan_of", "plan_property", "AxisPlan", "ICPlan", "LoopPlan", "PWMPlan", "QEPPlan",
           "SpeedPlan", "TimerPlan"]


def plan_of(cls, plan, *args, **kwargs):
    """``plan`` if one is given (it must be a ``cls``), else ``cls(*args, **kwargs)``."""
    if plan is None:
        return cls(*args, **kwargs)
    if not isinstance(plan, cls):
        raise TypeError(f"plan must be a {cls.__name__}, not {plan!r}")
    return plan


def plan_property(name):
    """A read-only property of a block that reads attribute ``name`` of its plan."""
    return property(lambda self: getattr(self._plan, name),
                    doc=f"``plan.{name}`` (see :mod:`description.plan`).")
