"""``simulate SYSTEM --users K``: the three-users study (Section V.B, Fig. 9) on another system.

The users, their repetitions and seeds are those of ``models/studies/three-users.toml``; this
only points the study at SYSTEM, keeps its first K users and applies --method/--iterations.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import ConfigError
from .cases import Study, expand
from .spec import study_dir

USERS_STUDY = "three-users.toml"


def users_study(system: str | Path, users: int, method: str | None = None, iterations: int | None = None) -> Study:
    """The three-users study run on ``system`` with its first ``users`` users."""
    path = study_dir() / USERS_STUDY

    def edit(data: dict) -> dict:
        data["study"]["system"] = str(Path(system).resolve())
        data["study"]["name"] = f"{Path(system).stem}-users"
        if method:
            data["study"]["method"] = method
        if iterations:
            data["study"]["iterations"] = iterations
        user = data["vary"][0]
        if users > len(user["values"]):
            raise ConfigError(
                str(path),
                "vary[0].values",
                users,
                f"--users: the study defines {len(user['values'])} users; K must be in [1, {len(user['values'])}]",
            )
        user["values"] = user["values"][:users]
        user["labels"] = user["labels"][:users]
        return data

    return expand(path, edit)
