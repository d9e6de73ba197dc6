"""`--zenoh-config examples/zenoh_tls.json5` as a newcomer runs it first: the certificates and the
user list it names are not there yet. Zenoh's own error named neither setting nor file ("UsrPwd
extension - From config. Invalid user-password dictionary file: No such file or directory (os
error 2). at /root/.cargo/git/checkouts/...", cut at 200 characters); now the first missing file
is named (the example listens on tls/127.0.0.1:7448 only; Zenoh refuses it before listening)."""

from pathlib import Path

import pytest

from datasets.live import LiveSession
from datasets.live_config import LiveConfig, TransportError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "zenoh_tls.json5"


def test_the_example_without_its_certificates_names_the_first_missing_file():
    with pytest.raises(TransportError) as error:
        LiveSession(LiveConfig(zenoh_config=EXAMPLE))
    assert str(error.value) == (f"{EXAMPLE}: transport.link.tls.root_ca_certificate names /etc/orchard/tls/ca.pem, "
                                "which does not exist")


def test_with_the_certificates_in_place_the_missing_user_list_is_named(tmp_path):
    text = EXAMPLE.read_text()
    for name in ("ca.pem", "robot.pem", "robot-key.pem"):
        (tmp_path / name).write_text("placeholder\n")
        text = text.replace(f"/etc/orchard/tls/{name}", str(tmp_path / name))
    config = tmp_path / "zenoh.json5"
    config.write_text(text)
    with pytest.raises(TransportError) as error:
        LiveSession(LiveConfig(zenoh_config=config))
    assert str(error.value) == (f"{config}: transport.auth.usrpwd.dictionary_file names /etc/orchard/zenoh_users.txt, "
                                "which does not exist")
