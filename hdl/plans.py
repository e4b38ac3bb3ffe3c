"""How a block stands on its plan (:mod:`description.plan`): it takes one, or builds one from
the same keyword parameters, and reads every derived fact from it."""

from description.plan import (AxisPlan, ICPlan, LoopPlan, PWMPlan, QEPPlan, SpeedPlan,
                              TimerPlan)


__all__ = ["Planned", "plan_of", "AxisPlan", "ICPlan", "LoopPlan", "PWMPlan", "QEPPlan",
           "SpeedPlan", "TimerPlan"]


def plan_of(cls, plan, *args, **kwargs):
    """``plan`` if one is given (it must be a ``cls``), else ``cls(*args, **kwargs)``."""
    if plan is None:
        return cls(*args, **kwargs)
    if not isinstance(plan, cls):
        raise TypeError(f"plan must be a {cls.__name__}, not {plan!r}")
    return plan


class Planned:
    """A block built from a plan (its ``_plan``), whose plan's facts read as its own:
    ``pwm.half_period`` is ``pwm.plan.half_period``, ``pi.latency`` is ``pi.plan.latency``.

    Only names the block does not define itself are looked up in the plan, so a block's
    ports and its own properties always win.
    """

    @property
    def plan(self):
        """The plan (:mod:`description.plan`) this block is built from."""
        return self._plan

    def __getattr__(self, name):
        plan = self.__dict__.get("_plan")
        if plan is not None and not name.startswith("_"):
            try:
                return getattr(plan, name)
            except AttributeError:
                pass
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
