"""``meshret recipes``: the shipped recipes and what each is for."""

from __future__ import annotations


def add_arguments(p) -> None:
    pass


def run(args) -> int:
    from ..config import list_recipes, recipe_description

    names = list_recipes()
    width = max(len(n) for n in names)
    for n in names:
        print(f"{n:<{width}}  {recipe_description(n)}")
    return 0
