"""The Orient base-station protocol: constants, packet layouts, scales, budget.

The normative description is ``docs/protocol.md``; this module is its
machine-readable half and the document's figures come from
:func:`bandwidth_budget`.

Every packet, in both directions, is ``COBS(body ‖ CRC16(body)) ‖ 0x00``
(:mod:`core.net.cobs`, :mod:`core.net.crc`, CRC little-endian).  A body
starts with the 6-byte header::

    offset size field
    0      u8   type          (PacketType)
    1      u8   device id     (0..14 = segment index = WIMU id; 0xFF = base)
    2      u16  TDMA frame    (frame counter mod 65536, little-endian)
    4      u8   sequence      (per-device packet counter mod 256)
    5      u8   flags         (Flag bits)

followed by the type's payload (all multi-byte fields little-endian).

Fixed-point scales (one LSB):

* quaternion component: 1/32767 (``round(q × 32767)``, the take file's
  fixed point too, so a captured take stores exactly the wire values);
* unit / raw accelerometer: 9.80665/2048 m/s² (±16 g full scale);
* raw gyroscope: (π/180)/16.4 rad/s (±1998 °/s);
* raw magnetometer: 0.15 µT (±4915 µT).

The int16 value -32768 (:data:`NO_VALUE`) means "no value" (a device's
NaN); ±32767 on an accelerometer axis means saturated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

#: Protocol version.  1: only the pelvis unit (device 0) sends QUAT_ACC.
#: 2: any unit may be in mode QUAT_ACC (its slot carries its specific force
#: beside its quaternion, the same 22-byte packet); a version-1 host reads a
#: version-2 stream as before (quaternions of every unit, the pelvis's
#: acceleration) and ignores the others' accelerations.
PROTOCOL_VERSION = 2
HEADER_SIZE = 6
CRC_SIZE = 2
#: Device id of the base station itself (frame-end, device list, ack).
BASE_ID = 0xFF
#: Most devices the frame-end mask can describe.
MAX_DEVICES = 16
#: Nominal TDMA frame rate, Hz (Young 2010 Section 3: 15 WIMUs at 64 Hz).
FRAME_RATE = 64.0
FRAME_MOD = 1 << 16

QUAT_SCALE = 1.0 / 32767.0
ACC_SCALE = 9.80665 / 2048.0
GYR_SCALE = math.radians(1.0) / 16.4
MAG_SCALE = 0.15
NO_VALUE = -32768
SATURATED = 32767
#: A decoded device quaternion whose norm differs from 1 by more than this
#: is flagged invalid (zero, garbage, or a device filter gone wrong).  The
#: fixed-point quantisation changes the norm by at most ~3e-5.
QUAT_NORM_TOL = 0.02


class PacketType(IntEnum):
    """Packet types.  < 0x80: base station → host; ≥ 0x80: host → base."""

    QUAT = 0x01  # 4 × i16 quaternion (w, x, y, z), × 32767
    QUAT_ACC = 0x02  # quaternion + 3 × i16 specific force (any unit in mode QUAT_ACC)
    RAW9 = 0x03  # 3 × i16 gyr, 3 × i16 acc, 3 × i16 mag (raw mode)
    STATUS = 0x04  # u16 battery mV, u8 link quality, i8 rssi dBm, u8 errors
    FRAME_END = 0x05  # u16 mask of devices the base received this frame
    DEVICE_LIST = 0x06  # u8 n, n × (u8 id, u8 mode, u8 capabilities)
    ACK = 0x07  # u8 command type, u8 result
    START = 0x81
    STOP = 0x82
    SET_RATE = 0x83  # u16 rate, Hz
    LIST = 0x84
    IDENTIFY = 0x85  # header device id = the unit to blink


#: Payload size (bytes after the header, before the CRC) of fixed-size types.
PAYLOAD_SIZE = {
    PacketType.QUAT: 8,
    PacketType.QUAT_ACC: 14,
    PacketType.RAW9: 18,
    PacketType.STATUS: 5,
    PacketType.FRAME_END: 2,
    PacketType.ACK: 2,
    PacketType.START: 0,
    PacketType.STOP: 0,
    PacketType.SET_RATE: 2,
    PacketType.LIST: 0,
    PacketType.IDENTIFY: 0,
}


class Flag:
    """Bits of the header flags byte (device → host packets)."""

    HAS_CONTACT = 0x01  # foot unit fitted with a pressure insole (Sec. 4.2.2)
    CONTACT = 0x02  # insole reports ground contact this frame
    ACC_SATURATED = 0x04  # device saw accelerometer saturation this frame
    NOT_CONVERGED = 0x08  # on-board filter still initialising: quat unusable


class ErrorBit:
    """Bits of the STATUS packet's error byte."""

    SENSOR_FAULT = 0x01
    MAG_DISTURBED = 0x02
    LOW_BATTERY = 0x04
    FILTER_RESET = 0x08
    CLOCK_SLIP = 0x10  # device missed the beacon and free-ran its slot


class Mode(IntEnum):
    """Device modes in a DEVICE_LIST entry."""

    QUAT = 0
    QUAT_ACC = 1
    RAW9 = 2


class Capability:
    HAS_CONTACT = 0x01


class AckResult(IntEnum):
    OK = 0
    UNKNOWN_COMMAND = 1
    BAD_ARGUMENT = 2
    NO_SUCH_DEVICE = 3


def packet_size(ptype, n_devices_listed=0) -> int:
    """Body + CRC size in bytes of a packet (before COBS and delimiter)."""
    if ptype == PacketType.DEVICE_LIST:
        return HEADER_SIZE + 1 + 3 * n_devices_listed + CRC_SIZE
    return HEADER_SIZE + PAYLOAD_SIZE[PacketType(ptype)] + CRC_SIZE


def wire_size(ptype, n_devices_listed=0) -> int:
    """Bytes on the serial line: body + CRC + 1 COBS code + 1 delimiter."""
    return packet_size(ptype, n_devices_listed) + 2


# ---------------------------------------------------------------- budget
@dataclass(frozen=True)
class Radio:
    """Air-time model of a TDMA radio: ``bitrate`` bit/s, ``phy_bytes`` of
    PHY overhead per transmission (preamble, sync/address, length), and
    ``guard_s`` of turnaround/guard time per slot."""

    name: str
    bitrate: float
    phy_bytes: int
    guard_s: float
    source: str = ""


#: The Orient WIMUs' radio (IEEE 802.15.4 O-QPSK, 250 kbit/s): PHY overhead
#: of preamble (4) + start delimiter (1) + length (1) bytes, guard of the
#: radio's 12-symbol (192 µs) turnaround per slot.
RADIO_250K = Radio("802.15.4 250 kbit/s", 250_000, 6, 192e-6,
                   "IEEE 802.15.4-2006 O-QPSK PHY: 4-byte preamble, SFD, PHR; aTurnaroundTime 12 symbols")
#: A current 2.4 GHz radio at 2 Mbit/s (Nordic nRF52840 class, its
#: proprietary 2 Mbit/s mode, or BLE 2M PHY framing): preamble 2 bytes (at
#: 2 Mbit/s), address 5 bytes, length 1 byte; our own CRC16 is counted in
#: the packet.  Guard 60 µs per slot: the radio's fast TX/RX ramp-up (40 µs)
#: plus 20 µs of timing slack (devices resynchronise to every beacon; a
#: 100 ppm clock drifts 1.6 µs over one 15.6 ms frame).
RADIO_2M = Radio("2 Mbit/s (nRF52 class)", 2_000_000, 8, 60e-6,
                 "nRF52840 product specification, RADIO: Nordic proprietary 2 Mbit/s mode, "
                 "PREAMBLE 2 bytes at 2 Mbit/s, ADDRESS 5, LENGTH 1; fast ramp-up 40 µs (assumed 20 µs slack)")
#: Radios by name (``orient serve --radio``).
RADIOS = {"250k": RADIO_250K, "2m": RADIO_2M}
#: The default network: a 2 Mbit/s air rate with every unit in mode QUAT_ACC
#: (docs/radio-budget.md measures the options).
DEFAULT_RADIO = RADIO_2M
#: On a 250 kbit/s network at 64 Hz at most 12 units fit in mode QUAT_ACC:
#: these (the pelvis, chest, thighs, shanks, feet, forearms and hands — the
#: segments that touch the ground); head and upper arms send QUAT.
ACC_SUBSET_250K = (0, 1, 4, 5, 7, 8, 9, 10, 11, 12, 13, 14)

# the 250 kbit/s model's constants (the original budget's names)
RADIO_BITRATE = RADIO_250K.bitrate
RADIO_PHY_BYTES = RADIO_250K.phy_bytes
RADIO_GUARD_S = RADIO_250K.guard_s
#: Over the air a device slot carries a shorter packet than the serial line:
#: the slot's position in the TDMA frame already identifies the device and
#: the beacon carries the frame counter, so a device sends type, sequence
#: and flags (3 bytes) + payload + CRC; the base station adds device id and
#: frame counter when it forwards the packet to the host.  The beacon is
#: type + frame counter + CRC; status goes in one shared slot per frame
#: (devices take turns, ``frame % n_devices``).
AIR_DEVICE_HEADER = 3
AIR_BEACON_BYTES = 1 + 2 + CRC_SIZE


def air_packet_size(ptype) -> int:
    """Over-the-air size (header + payload + CRC) of a device packet."""
    return AIR_DEVICE_HEADER + PAYLOAD_SIZE[PacketType(ptype)] + CRC_SIZE


def slot_time(packet_bytes: int, radio: Radio = RADIO_250K) -> float:
    """Air time of one TDMA slot, seconds: PHY overhead + packet at the bit
    rate, plus the guard (turnaround) time."""
    return (radio.phy_bytes + packet_bytes) * 8 / radio.bitrate + radio.guard_s


def frame_air_time(n_devices: int, pelvis_acc=True, raw=False, status_slot=True, acc_devices=None,
                   radio: Radio = RADIO_250K) -> float:
    """Air time of one TDMA frame, seconds: beacon + one slot per device
    + one shared status slot.  ``acc_devices``: how many of the (non-raw)
    devices are in mode QUAT_ACC, their slot longer by 3 × i16 (default:
    1 — the pelvis — if ``pelvis_acc``, else 0); ``raw``: every device in
    raw mode (RAW9)."""
    per = air_packet_size(PacketType.RAW9 if raw else PacketType.QUAT)
    t = slot_time(AIR_BEACON_BYTES, radio)
    t += n_devices * slot_time(per, radio)
    if acc_devices is None:
        acc_devices = 1 if pelvis_acc and n_devices > 0 else 0
    if not raw:
        k = min(int(acc_devices), n_devices)
        t += k * (air_packet_size(PacketType.QUAT_ACC) - air_packet_size(PacketType.QUAT)) * 8 / radio.bitrate
    if status_slot:
        t += slot_time(air_packet_size(PacketType.STATUS), radio)
    return t


def serial_bytes_per_frame(n_devices: int, acc_devices: int = 1) -> int:
    """Bytes per frame on the base station → host serial line: a QUAT or
    QUAT_ACC packet per device, FRAME_END and STATUS (COBS + delimiter
    included)."""
    k = min(int(acc_devices), n_devices)
    return ((n_devices - k) * wire_size(PacketType.QUAT) + k * wire_size(PacketType.QUAT_ACC)
            + wire_size(PacketType.FRAME_END) + wire_size(PacketType.STATUS))


#: Frame rates the base station accepts (SET_RATE).
TDMA_RATES = (16, 32, 64)


def acc_budget(radio: Radio, n_devices=15, acc_devices=15, rate=FRAME_RATE) -> dict:
    """One option of the all-units-acceleration budget (docs/radio-budget.md):
    the frame's air time and utilisation with ``acc_devices`` of the
    ``n_devices`` in mode QUAT_ACC at ``rate`` Hz on ``radio``; whether it
    fits; the most QUAT_ACC units that fit at ``rate``; the highest frame
    rate (and the highest of :data:`TDMA_RATES`) with that many; the most
    devices in raw mode (RAW9) that fit beside the others' QUAT_ACC slots;
    the serial line's byte rate."""
    period = 1.0 / rate
    air = frame_air_time(n_devices, acc_devices=acc_devices, radio=radio)
    max_acc = max(k for k in range(n_devices + 1) if k == 0 or frame_air_time(n_devices, acc_devices=k, radio=radio) <= period)
    max_rate = 1.0 / air
    raw_extra = (air_packet_size(PacketType.RAW9) - air_packet_size(PacketType.QUAT_ACC)) * 8 / radio.bitrate
    max_raw = max(r for r in range(n_devices + 1)
                  if r == 0 or frame_air_time(n_devices, acc_devices=n_devices, radio=radio) + r * raw_extra <= period)
    ser = serial_bytes_per_frame(n_devices, acc_devices) * rate
    return {
        "radio": radio.name, "n_devices": n_devices, "acc_devices": int(acc_devices), "rate_hz": float(rate),
        "frame_air_time_s": air, "utilisation": air / period, "fits": air <= period, "margin_s": period - air,
        "max_acc_devices_at_rate": max_acc, "max_rate_hz": max_rate,
        "max_tdma_rate_hz": max((r for r in TDMA_RATES if r <= max_rate), default=0),
        "max_raw_devices": max_raw if frame_air_time(n_devices, acc_devices=n_devices, radio=radio) <= period else 0,
        "serial_bytes_per_frame": serial_bytes_per_frame(n_devices, acc_devices),
        "serial_min_baud": ser * 10,
    }


def bandwidth_budget(n_devices=15, rate=FRAME_RATE) -> dict:
    """The bandwidth budget of ``docs/radio-budget.md`` (cf. Young 2010 Table 1).

    Returns per-device payload and on-air bit rates, the frame's air time
    and utilisation of the 250 kbit/s radio at ``rate`` Hz, the most devices
    that fit at ``rate``, the highest rate for ``n_devices``, and the serial
    byte rate (COBS + delimiter) the host link must carry.
    """
    period = 1.0 / rate
    air = frame_air_time(n_devices)
    q_bits = 4 * 16
    per_dev_payload = q_bits * rate
    per_dev_air = slot_time(air_packet_size(PacketType.QUAT)) * RADIO_BITRATE * rate
    max_dev = 0
    while frame_air_time(max_dev + 1) <= period:
        max_dev += 1
    max_rate = 1.0 / air
    serial_bytes_per_frame = (
        n_devices * wire_size(PacketType.QUAT)
        + (wire_size(PacketType.QUAT_ACC) - wire_size(PacketType.QUAT))
        + wire_size(PacketType.FRAME_END)
        + wire_size(PacketType.STATUS)
    )
    serial_rate = serial_bytes_per_frame * rate
    raw_air = frame_air_time(n_devices, raw=True)
    return {
        "n_devices": n_devices,
        "rate_hz": rate,
        "payload_bits_per_device": q_bits,
        "payload_bps_per_device": per_dev_payload,
        "air_bps_per_device": per_dev_air,
        "frame_period_s": period,
        "frame_air_time_s": air,
        "utilisation": air / period,
        "margin_s": period - air,
        "max_devices_at_rate": max_dev,
        "max_rate_hz": max_rate,
        "max_rate_tdma_hz": max(r for r in (16, 32, 48, 64, 72, 80, 96, 100, 128) if r <= max_rate) if max_rate >= 16 else 0,
        "serial_bytes_per_frame": serial_bytes_per_frame,
        "serial_bytes_per_s": serial_rate,
        "serial_min_baud": serial_rate * 10,  # 8N1: 10 bits per byte
        "raw_frame_air_time_s": raw_air,
        "raw_max_rate_hz": 1.0 / raw_air,
    }


def frame_delta(a16, b16):
    """Signed difference ``b - a`` of 16-bit frame counters, in
    [-32768, 32767] (vectorised)."""
    d = (np.asarray(b16, dtype=np.int64) - np.asarray(a16, dtype=np.int64)) % FRAME_MOD
    return np.where(d >= FRAME_MOD // 2, d - FRAME_MOD, d)
