"""The run's Zenoh ACL with the formation nodes composed into their autopilots
(``zenoh_auth.access_control(composed=True)``, ``slung sitl --formation composed``): each
vehicle's session owns its own and its formation node's keys and tokens, nothing more; the
separate run's ACL is unchanged (messages.py's table: 8 published keys, with each autopilot's
param_update, and 4 tokens)."""
from __future__ import annotations

import pytest

from autopilot.links import zenoh_auth

pytestmark = pytest.mark.unit

NS = "acl"


def _denied(acl: dict, role: int) -> tuple[set, set]:
    name = zenoh_auth.ROLE_NAMES[role]
    rules = {r["id"]: set(r["key_exprs"]) for r in acl["rules"]}
    return rules[f"not_{name}_puts"], rules[f"not_{name}_tokens"]


def _key(topic, agent=None):
    return f"slung/v2/{NS}/{topic}" + (f"/{agent}" if agent else "")


def test_composed_acl_gives_each_vehicle_its_formation_nodes_keys():
    sep, comp = zenoh_auth.access_control(NS), zenoh_auth.access_control(NS, composed=True)
    # separate (unchanged): autopilot 1 may not put formation node 1's setpoint nor the L1 share
    puts, tokens = _denied(sep, 0)
    # it owns estimate/1, reference and param_update/1 of the 8 keys
    assert _key("setpoint", 1) in puts and _key("l1_share", 2) in puts and len(puts) == 8 - 3
    assert len(tokens) == 4 - 1
    # composed: vehicle 1's session owns estimate/1, reference, param_update/1, setpoint/1,
    # l1_share/2 and two tokens
    puts, tokens = _denied(comp, 0)
    assert puts == {_key("estimate", 2), _key("setpoint", 2), _key("param_update", 2)}
    assert tokens == {f"slung/v2/{NS}/alive/autopilot2", f"slung/v2/{NS}/alive/formation2"}
    puts, tokens = _denied(comp, 1)
    assert puts == {_key("estimate", 1), _key("reference"), _key("setpoint", 1), _key("l1_share", 2),
                    _key("param_update", 1)}
    assert len(tokens) == 2
    # the ground station still owns nothing: every one of the 8 keys and 4 tokens is denied from it
    puts, tokens = _denied(comp, 4)
    assert len(puts) == 8 and len(tokens) == 4


def test_credentials_carry_the_mode(tmp_path):
    cred = zenoh_auth.load_credentials(zenoh_auth.write_credentials(tmp_path / "c", composed=True))
    assert cred["composed"] is True
    assert zenoh_auth.load_credentials(zenoh_auth.write_credentials(tmp_path / "s"))["composed"] is False
