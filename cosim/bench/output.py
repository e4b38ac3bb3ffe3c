"""How every benchmark prints its figures."""

import json


__all__ = ["print_result"]


def print_result(result, *, as_json):
    """Print a benchmark's figures: one JSON object, or one ``name  value`` line each."""
    if as_json:
        print(json.dumps(result))
        return
    width = max(map(len, result))
    for key, value in result.items():
        print(f"{key:<{width}}  {value}")
