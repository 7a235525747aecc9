"""An acoustic channel for the emulator: modems, propagation, packet success, MAC, decisions.

Pure (no Zenoh, no files): seconds of simulation time, positions in NED metres. The emulator
(network/emulator.py) feeds it each node's value and position every step and relays what it
decides. The model, its approximations and every constant's source: docs/channel.md.
"""

from .channel import CAUSES, AcousticChannel
from .mac import Aloha, Mac, Tdma
from .modem import GAMMA_PAYLOAD_BITS, MODEMS, Modem
from .propagation import SOUND_SPEED
from .success import PhysicalSuccess, RangeSuccess, SuccessModel

__all__ = ["AcousticChannel", "Aloha", "CAUSES", "GAMMA_PAYLOAD_BITS", "MODEMS", "Mac", "Modem",
           "PhysicalSuccess", "RangeSuccess", "SOUND_SPEED", "SuccessModel", "Tdma"]
