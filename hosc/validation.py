"""The checks every config's validate() uses, so that a bad value is answered the same way everywhere:
"<field>=<value> is out of range; allowed: <low> <= <field> <= <high>" or "... is not allowed; allowed: ..."."""

import math


def check_range(
    field: str,
    value: float,
    low: float,
    high: float,
    *,
    low_open: bool = False,
    high_open: bool = False,
    bounds_from: str | None = None,
) -> None:
    """Raises ValueError unless low <= value <= high (low < value with low_open, value < high with high_open); NaN
    is out of every range. high=math.inf with high_open: any finite value from low up. bounds_from: the fields that
    set low or high, when other fields do (the message names them: a change of those can take this field out of
    its range)."""
    ok = (
        (value > low if low_open else value >= low)
        and (value < high if high_open else value <= high)
        and not math.isnan(value)
    )
    if not ok:
        low_sign = "<" if low_open else "<="
        high_sign = "<" if high_open else "<="
        source = f" (from {bounds_from})" if bounds_from else ""
        raise ValueError(
            f"{field}={value!r} is out of range; allowed: {low} {low_sign} {field} {high_sign} {high}{source}"
        )


def check_choice(field: str, value: str, allowed: tuple[str, ...]) -> None:
    """Raises ValueError unless value is one of allowed."""
    if value not in allowed:
        raise ValueError(f"{field}={value!r} is not allowed; allowed: {', '.join(allowed)}")
