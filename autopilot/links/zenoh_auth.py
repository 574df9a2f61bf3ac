"""Who may join a run's Zenoh session and what each process may publish, from Zenoh's own
configuration (ARCHITECTURE.md, Trust).

- **Authentication**: Zenoh's user-password authentication (``transport.auth.usrpwd``). Each
  process of a run is a Zenoh user named after its role (``ROLE_NAMES``) with a random password
  per run; every peer holds the run's dictionary (``user:password`` lines), so a process that
  does not know a password cannot open a transport to any of them: it reads nothing and
  publishes nothing.
- **Access control**: Zenoh's ACL (``access_control``) in every peer. A message arriving from
  an authenticated peer (ingress) on a key that another role publishes is denied: a process
  may publish only its own topics (``PUBLISHES``, the table of ``messages.py``) and declare
  only its own liveliness token. Everything else is allowed (the authentication keeps
  strangers out; the allowed set is then exactly the formation's data flow).

A run's credentials are one JSON file (``write_credentials``: ``{"dictionary_file": ...,
"passwords": {role name: password}}``, mode 0600, next to the dictionary), named to each
process by the environment variable ``AUTH_ENV`` (the launcher sets it for its children).
Without it the session is open, as before (a run by hand, the unit tests).
"""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from autopilot.protocols.messages import PREFIX, VERSION

AUTH_ENV = "SLUNG_ZENOH_AUTH"  # path of the run's credentials file (JSON); absent: no authentication
ROLE_NAMES = ("autopilot1", "autopilot2", "formation1", "formation2", "ground")  # Zenoh role j -> user
# role -> the (topic, agent) it publishes (autopilot/protocols/messages.py's table)
PUBLISHES = {0: (("estimate", 1), ("reference", None), ("param_update", 1)),
             1: (("estimate", 2), ("param_update", 2)),
             2: (("setpoint", 1), ("l1_share", 2)), 3: (("setpoint", 2),), 4: ()}
TOKENS = {0: "autopilot1", 1: "autopilot2", 2: "formation1", 3: "formation2", 4: None}  # liveliness token names
# ``slung sitl --formation composed``: formation node i runs inside autopilot i's process, on its
# session, which then publishes both roles' topics and declares both tokens
COMPOSED_OWNER = {2: 0, 3: 1}


def owned_roles(role: int, composed: bool = False) -> set:
    """The roles whose topics and tokens the session of ``role`` owns."""
    return {role} | ({r for r, owner in COMPOSED_OWNER.items() if owner == role} if composed else set())


class ZenohAuthError(ValueError):
    """A credentials file that cannot be used: names the file and the field."""


def _topic_key(namespace: str, topic: str, agent) -> str:
    k = f"{PREFIX}/v{VERSION}/{namespace}/{topic}"
    return k if agent is None else f"{k}/{agent}"


def write_credentials(folder: Path, composed: bool = False) -> Path:
    """A fresh set of per-run passwords: ``folder/zenoh_users.txt`` (Zenoh's dictionary) and
    ``folder/zenoh_auth.json`` (what ``AUTH_ENV`` names; ``composed``: the formation nodes run
    in their autopilots' processes, ``COMPOSED_OWNER``). Returns the JSON's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    passwords = {name: secrets.token_hex(16) for name in ROLE_NAMES}
    dictionary = folder / "zenoh_users.txt"
    auth = folder / "zenoh_auth.json"
    write_private(dictionary, "".join(f"{u}:{p}\n" for u, p in passwords.items()))
    write_private(auth, json.dumps({"dictionary_file": str(dictionary.resolve()), "passwords": passwords,
                                    "composed": bool(composed)}, indent=1))
    return auth


def write_private(path: Path, text: str) -> None:
    """``text`` to ``path``, readable by its owner only (mode 0600 from creation on)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def load_credentials(path: str | os.PathLike) -> dict:
    """The credentials file's content, checked (every role has a password, the dictionary exists)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ZenohAuthError(f"{path}: cannot read the Zenoh credentials ({e})") from None
    pw = d.get("passwords") if isinstance(d, dict) else None
    if not isinstance(pw, dict) or sorted(pw) != sorted(ROLE_NAMES):
        raise ZenohAuthError(f"{path}: 'passwords' must name every role {list(ROLE_NAMES)}")
    if not isinstance(d.get("dictionary_file"), str) or not Path(d["dictionary_file"]).is_file():
        raise ZenohAuthError(f"{path}: 'dictionary_file' {d.get('dictionary_file')!r} is not a file")
    if not isinstance(d.get("composed", False), bool):
        raise ZenohAuthError(f"{path}: 'composed' must be true or false, got {d.get('composed')!r}")
    return d


def access_control(namespace: str, composed: bool = False) -> dict:
    """Zenoh's ACL block for a run: for each role, ingress puts on the other roles' keys and
    liveliness tokens other than its own are denied (``composed``: an autopilot's own include
    its formation node's, ``COMPOSED_OWNER``)."""
    rules, subjects, policies = [], [], []
    for role, name in enumerate(ROLE_NAMES):
        mine = owned_roles(role, composed)
        others = [_topic_key(namespace, t, a) for r, pubs in PUBLISHES.items() if r not in mine for t, a in pubs]
        tokens = [f"{PREFIX}/v{VERSION}/{namespace}/alive/{n}" for r, n in TOKENS.items() if r not in mine and n]
        rules.append({"id": f"not_{name}_puts", "messages": ["put", "delete"], "flows": ["ingress"],
                      "permission": "deny", "key_exprs": others})
        rules.append({"id": f"not_{name}_tokens", "messages": ["liveliness_token"], "flows": ["ingress"],
                      "permission": "deny", "key_exprs": tokens})
        subjects.append({"id": f"s_{name}", "usernames": [name]})
        policies.append({"rules": [f"not_{name}_puts", f"not_{name}_tokens"], "subjects": [f"s_{name}"]})
    return {"enabled": True, "default_permission": "allow", "rules": rules, "subjects": subjects,
            "policies": policies}


def secure(cfg: dict, role: int, namespace: str, credentials: dict) -> dict:
    """``cfg`` (a Zenoh configuration dict) with the run's authentication and ACL for ``role``."""
    name = ROLE_NAMES[role]
    out = dict(cfg)
    out["transport"] = {"auth": {"usrpwd": {"user": name, "password": credentials["passwords"][name],
                                            "dictionary_file": credentials["dictionary_file"]}}}
    out["access_control"] = access_control(namespace, credentials.get("composed", False))
    return out


def from_env() -> dict | None:
    """The credentials named by ``AUTH_ENV``, or None when it is unset."""
    path = os.environ.get(AUTH_ENV)
    return load_credentials(path) if path else None
