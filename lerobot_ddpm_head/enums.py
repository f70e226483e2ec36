"""`ConfigEnum`: an enum whose members are parsed from a config string, once, at validation time.

A subclass states the config field it is read from, what its values are called in an error message and,
optionally, aliases::

    class BetaSchedule(ConfigEnum, field="beta_schedule", noun="noise schedule",
                       aliases={"cosine": "squaredcos_cap_v2"}):
        LINEAR = "linear"
        ...

    BetaSchedule.parse("cosine")  # -> BetaSchedule.SQUAREDCOS_CAP_V2 (so does BetaSchedule("cosine"))
    BetaSchedule.parse("cosin")   # ValueError: `beta_schedule`='cosin' is not a known noise schedule; use one of ...
"""

from __future__ import annotations

import enum
from typing import Self


class ConfigEnum(enum.Enum):
    """An enum of config strings with one `parse` for all of them: aliases resolve, unknown values raise a
    one-line ``ValueError`` naming the field, the value and every accepted spelling."""

    def __init_subclass__(cls, *, field: str = "", noun: str = "value", aliases: dict[str, str] | None = None, **kw):
        super().__init_subclass__(**kw)
        # (members do not exist yet: aliases map to member *values*, resolved on lookup in `_missing_`)
        cls._config_field = field
        cls._config_noun = noun
        cls._config_aliases = dict(aliases or {})

    @classmethod
    def _missing_(cls, value: object) -> Self | None:
        # Called by Enum when `value` is no member's value: the place where aliases resolve.
        if isinstance(value, str) and value in cls._config_aliases:
            return cls(cls._config_aliases[value])
        return None

    @classmethod
    def parse(cls, name: object, field: str | None = None) -> Self:
        """The member named by the config string `name` (a value or an alias); `field` overrides the config
        field named in the error message."""
        try:
            return cls(name)
        except ValueError:
            valid = ", ".join([repr(m.value) for m in cls] + [repr(a) for a in cls._config_aliases])
            raise ValueError(
                f"`{field or cls._config_field}`={name!r} is not a known {cls._config_noun}; use one of {valid}."
            ) from None
