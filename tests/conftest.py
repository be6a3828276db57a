import pytest

from wpl_mbd.config import load_scenario


@pytest.fixture(scope="session")
def paper_sim():
    return load_scenario("paper-sim")


def with_changes(scenario, **changes):
    """A copy of ``scenario`` with ``section__key=value`` changes, validated again."""
    data = scenario.model_dump()
    for name, value in changes.items():
        section, key = name.split("__")
        data[section][key] = value
    return type(scenario).model_validate(data)
