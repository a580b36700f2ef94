"""The ground-station server with the host's storage and signing, and as QGroundControl reads it.

Server-level (pure, stepped time), with the real `BoatState` and `BoatSigning`:
an unsigned heartbeat on a link that requires signing does not count for the
GCS failsafe, SETUP_SIGNING only on a trusted link, PREFLIGHT_STORAGE and the
reboot, the version banner and AUTOPILOT_VERSION. Then the parameters
QGroundControl reads without checking that they exist (read from its sources:
APMRadioComponent, APMSensorsComponent, APMAirframeComponent, the flight modes
and safety pages), evaluated with QGroundControl's own setup-complete rules.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import GcsWire, command_long, gcs_heartbeat, make_server, of_type, texts

from autopilot.config import load_config
from autopilot.gcs.identity import FLIGHT_SW_VERSION
from autopilot.params import Params
from autopilot.signing import BoatSigning
from autopilot.state import BoatState, ParamLayers, ParamStore, StateDir

KEY = hashlib.sha256(b"passphrase").digest()


def signing(required: list[int], trusted: list[int]) -> BoatSigning:
    return BoatSigning(
        None, command_line_key=KEY, required=required, trusted=trusted, unix_now=lambda: 1.8e9
    )


def signed_wire(wire: GcsWire) -> None:
    """The station signs, and the server's side checks (as the link's parser does)."""
    wire.gcs.signing.secret_key = KEY
    wire.gcs.signing.sign_outgoing = True
    wire.gcs.signing.timestamp = 100
    wire.gcs_parser.signing.secret_key = KEY


def test_on_a_signed_link_only_a_signed_heartbeat_keeps_the_failsafe_quiet() -> None:
    server, vehicle = make_server(signing=signing(required=[0], trusted=[]))
    wire = GcsWire(server, link=0)  # greets with an unsigned heartbeat
    assert vehicle.gcs_heard == []
    signed_wire(wire)
    wire.send(gcs_heartbeat(), 1.0)
    assert vehicle.gcs_heard == [1.0]
    open_link = GcsWire(server, link=1)  # a link without signing: as before
    assert vehicle.gcs_heard == [1.0, 0.0]
    del open_link


def test_setup_signing_only_on_a_trusted_link() -> None:
    keys = signing(required=[0, 1], trusted=[1])
    server, _ = make_server(signing=keys)
    setup = mav.MAVLink_setup_signing_message(1, 1, list(bytes(range(32))), 5)
    replies = GcsWire(server, link=0).send(setup, 0.0)
    assert texts(replies) == ["SETUP_SIGNING refused: gcs0 is not a trusted link ([links] trusted)"]
    assert keys.signing is not None and keys.signing.secret_key == KEY
    assert server.refusals == {"SETUP_SIGNING": {"link": 1}}
    assert texts(GcsWire(server, link=1).send(setup, 0.0)) == []
    assert keys.signing.secret_key == bytes(range(32))
    assert keys.take_events() == ["Signing key set (SETUP_SIGNING on gcs1)"]
    remove = mav.MAVLink_setup_signing_message(1, 1, [0] * 32, 0)  # MAVProxy's `signing remove`
    GcsWire(server, link=1).send(remove, 0.0)
    assert keys.signing is None and not keys.requires_signing(0)


def storage(tmp_path: Path, params: Params) -> BoatState:
    state = StateDir(tmp_path / "state")
    return BoatState(state, ParamStore(state, params, ParamLayers(config_file={"WP_SPEED": 1.2})))


def test_preflight_storage_and_reboot_as_ardupilot(tmp_path: Path) -> None:
    params = Params(overrides={"WP_SPEED": 1.2})
    host = storage(tmp_path, params)
    server, _ = make_server(params=params, storage=host)
    wire = GcsWire(server)
    wire.send(mav.MAVLink_param_set_message(1, 1, b"WP_SPEED", 2.0, 9), 0.0)
    for param1 in (0.0, 1.0):  # read and write: DENIED, every set is stored already
        (ack,) = of_type(wire.send(command_long(245, param1), 0.0), "COMMAND_ACK")
        assert ack.result == mav.MAV_RESULT_DENIED
    replies = wire.send(command_long(245, 2.0), 0.0)
    (ack,) = of_type(replies, "COMMAND_ACK")
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert texts(replies) == ["All parameters reset, reboot board"]
    assert params["WP_SPEED"] == 2.0  # until the reboot
    replies = wire.send(command_long(246, 1.0), 0.0)
    assert of_type(replies, "COMMAND_ACK")[0].result == mav.MAV_RESULT_ACCEPTED
    assert params["WP_SPEED"] == 1.2  # the config file's, stored values forgotten
    host.close()
    assert (tmp_path / "state" / "params.json").read_text().count('"params": {}') == 1


def test_banner_and_version_say_a_development_build_of_rover_4_6_3() -> None:
    server, _ = make_server()
    wire = GcsWire(server)
    replies = wire.send(command_long(mav.MAV_CMD_DO_SEND_BANNER), 0.0)
    assert of_type(replies, "COMMAND_ACK")[0].result == mav.MAV_RESULT_ACCEPTED
    first, frame = texts(replies)
    assert first.startswith("jetpilot V") and "Rover 4.6.3 dev" in first
    assert frame.startswith("Frame: BOAT")
    (version,) = of_type(wire.send(command_long(512, 148.0), 0.0), "AUTOPILOT_VERSION")
    assert version.flight_sw_version == FLIGHT_SW_VERSION == (4 << 24) | (6 << 16) | (3 << 8) | 0
    assert version.flight_sw_version & 0xFF == mav.FIRMWARE_VERSION_TYPE_DEV


# --- as QGroundControl reads the parameters ------------------------------------------------


def qgc_reads(values: Params) -> list[str]:
    """Every name the APM plugin's components read on connect (missing ones raise QGC's
    "parameters are missing" dialog)."""
    radio = ["RCMAP_ROLL", "RCMAP_PITCH", "RCMAP_YAW", "RCMAP_THROTTLE"]
    for name in radio[:]:
        channel = int(values[name])
        radio += [f"RC{channel}_MIN", f"RC{channel}_MAX", f"RC{channel}_TRIM"]
    sensors = ["COMPASS_DEV_ID", "COMPASS_USE", "COMPASS_OFS_X", "COMPASS_OFS_Y", "COMPASS_OFS_Z"]
    sensors += ["COMPASS_DEV_ID2", "COMPASS_DEV_ID3", "INS_ACCOFFS_X", "INS_ACCOFFS_Y"]
    sensors += ["INS_ACCOFFS_Z"]
    modes = ["MODE_CH", *(f"MODE{n}" for n in range(1, 7))]
    safety = ["FS_GCS_ENABLE", "FS_TIMEOUT", "FS_OPTIONS", "FS_ACTION", "ARMING_CHECK"]
    return [*radio, *sensors, *modes, *safety, "FRAME_CLASS"]


def test_every_parameter_qgroundcontrol_reads_on_connect_exists() -> None:
    config = load_config()
    params = Params(overrides=dict(config.params))
    missing = [name for name in qgc_reads(params) if name not in params]
    assert missing == []


def test_qgroundcontrols_setup_rules_on_our_values_tell_the_truth() -> None:
    """APMRadioComponent::setupComplete, APMAirframeComponent, APMSensorsComponent."""
    params = Params(overrides=dict(load_config().params))
    channels = [int(params[f"RCMAP_{axis}"]) for axis in ("ROLL", "PITCH", "YAW", "THROTTLE")]
    radio_done = all(c > 0 for c in channels) and any(
        (params[f"RC{c}_MIN"], params[f"RC{c}_MAX"], params[f"RC{c}_TRIM"]) != (1100, 1900, 1500)
        for c in channels
    )
    assert radio_done  # no receiver to calibrate: the override range is MAVLink's 1000..2000
    assert params["FRAME_CLASS"] != 0  # a boat
    compass_needed = (
        params["COMPASS_DEV_ID"] != 0
        and params["COMPASS_USE"] != 0
        and any(params[f"COMPASS_OFS_{a}"] == 0.0 for a in "XYZ")
    )
    assert not compass_needed  # the config's hard iron (a measured offset) is what they say
    accel_needed = all(params[f"INS_ACCOFFS_{a}"] == 0.0 for a in "XYZ")
    assert accel_needed  # no accelerometer calibration happened, and none is claimed
    assert Params()["COMPASS_OFS_X"] == 0.0  # without a config, no compass calibration either
