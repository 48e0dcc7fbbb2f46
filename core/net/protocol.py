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
* pelvis / raw accelerometer: 9.80665/2048 m/s² (±16 g full scale);
* raw gyroscope: (π/180)/16.4 rad/s (±1998 °/s);
* raw magnetometer: 0.15 µT (±4915 µT).

The int16 value -32768 (:data:`NO_VALUE`) means "no value" (a device's
NaN); ±32767 on an accelerometer axis means saturated.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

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
    QUAT_ACC = 0x02  # quaternion + 3 × i16 specific force (pelvis unit)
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
#: Radio model for the bandwidth budget (an IEEE 802.15.4-class 250 kbit/s
#: O-QPSK radio, as the Orient WIMUs use): per transmitted frame a PHY
#: overhead of preamble (4) + start delimiter (1) + length (1) bytes, and a
#: guard time per TDMA slot of the radio's 12-symbol (192 µs) turnaround.
RADIO_BITRATE = 250_000
RADIO_PHY_BYTES = 6
RADIO_GUARD_S = 192e-6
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


def slot_time(packet_bytes: int) -> float:
    """Air time of one TDMA slot, seconds: PHY overhead + packet at the bit
    rate, plus the guard (turnaround) time."""
    return (RADIO_PHY_BYTES + packet_bytes) * 8 / RADIO_BITRATE + RADIO_GUARD_S


def frame_air_time(n_devices: int, pelvis_acc=True, raw=False, status_slot=True) -> float:
    """Air time of one TDMA frame, seconds: beacon + one slot per device
    (the pelvis slot longer by its acceleration) + one shared status slot."""
    per = air_packet_size(PacketType.RAW9 if raw else PacketType.QUAT)
    t = slot_time(AIR_BEACON_BYTES)
    t += n_devices * slot_time(per)
    if pelvis_acc and not raw and n_devices > 0:
        t += (air_packet_size(PacketType.QUAT_ACC) - air_packet_size(PacketType.QUAT)) * 8 / RADIO_BITRATE
    if status_slot:
        t += slot_time(air_packet_size(PacketType.STATUS))
    return t


def bandwidth_budget(n_devices=15, rate=FRAME_RATE) -> dict:
    """The bandwidth budget of ``docs/protocol.md`` (cf. Young 2010 Table 1).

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
