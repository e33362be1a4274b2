"""The method table of the agents is the schema's list of methods, in its order."""

from __future__ import annotations

import pytest

from agents.methods import METHODS, method
from commcp_runtime import schema
from commcp_runtime.errors import CommCPError


def test_the_agents_define_exactly_the_schemas_methods_in_order() -> None:
    assert tuple(METHODS) == schema.METHODS


def test_an_unknown_method_names_the_known_ones() -> None:
    with pytest.raises(CommCPError, match="one of commcp, no-cp"):
        method("greedy")
