"""The secrets of one SITL run (ARCHITECTURE.md, Trust), made fresh by the launcher and handed
to its children, written into the run's folder with mode 0600:

- **MAVLink 2 signing** (``contract.signing``) of the ground-station links, on by default:
  ``mavlink_signing.key`` (64 hex characters) is SHA-256 of the passphrase in
  ``mavlink_signing.txt``, which is how MAVProxy (``signing setup <passphrase>``) and
  QGroundControl derive a key, so a user's own ground station joins with the passphrase. The
  autopilots get ``--signing-key``; the launcher's own ground station signs with the same key.
  ``--signing off`` flies unsigned (unmodified clients); ``--signing-passphrase`` sets the
  passphrase instead of a random one.
- **The HIL token** (``contract.hil``): the simulator serves only the autopilots that present
  it (environment ``SLUNG_HIL_TOKEN``: not on a command line that ``ps`` shows).
- **Zenoh credentials** (``autopilot.links.zenoh_auth``): one user per process, ACL on every
  peer (environment ``SLUNG_ZENOH_AUTH``).
"""
from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from pathlib import Path

from autopilot.links import zenoh_auth
from contract import hil
from contract.signing import write_key_file

KEY_FILE = "mavlink_signing.key"
PASSPHRASE_FILE = "mavlink_signing.txt"


@dataclass(frozen=True)
class RunTrust:
    hil_token: str
    zenoh_auth: Path  # the credentials file (zenoh_auth.AUTH_ENV)
    signing_key: bytes | None  # None: signing off
    key_file: Path | None

    def env(self) -> dict:
        """What every child's environment gets."""
        return {hil.TOKEN_ENV: self.hil_token, zenoh_auth.AUTH_ENV: str(self.zenoh_auth)}

    def autopilot_args(self) -> list[str]:
        return ["--signing-key", str(self.key_file)] if self.key_file else []

    def zenoh_credentials(self) -> dict:
        return zenoh_auth.load_credentials(self.zenoh_auth)

    def describe(self) -> str:
        if self.key_file is None:
            return "MAVLink signing off"
        return (f"MAVLink signing on: key {self.key_file} (SHA-256 of the passphrase in "
                f"{self.key_file.with_name(PASSPHRASE_FILE)}: MAVProxy 'signing setup <passphrase>')")


def create(out: Path, signing: bool = True, passphrase: str | None = None, composed: bool = False) -> RunTrust:
    """Fresh secrets for the run in ``out`` (see the module docstring); ``composed``: the
    formation nodes run in their autopilots' processes (their Zenoh keys are the autopilots')."""
    out = Path(out)
    key_file = None
    key = None
    if signing:
        phrase = passphrase if passphrase else secrets.token_urlsafe(12)
        key = hashlib.sha256(phrase.encode()).digest()
        key_file = out / KEY_FILE
        write_key_file(key_file, key, overwrite=True)
        zenoh_auth.write_private(out / PASSPHRASE_FILE, phrase + "\n")
    return RunTrust(hil.new_token(), zenoh_auth.write_credentials(out / "zenoh", composed), key, key_file)
