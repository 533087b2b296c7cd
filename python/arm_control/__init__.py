"""Python side of the arm control system: messages, clients and external laws.

- ``arm_control.messages``: the bus messages of ``ipc-types`` in ctypes, with
  their iceoryx2 type names, and the constants clients need;
- ``arm_control.config``: the iceoryx2 configuration of our processes (root
  and prefix per user and ``ARM_IOX_DOMAIN``), nodes, service names and
  openers with the services' own settings;
- ``arm_control.client``: ``ArmClient``, what ``armctl`` does, as a library.

docs/python.md has the reference and an example.
"""

from .client import Answer, ArmClient, Reader, Rejected
from .config import ArmError, NoSystem, OpenError, RootError, service_name

__all__ = [
    "Answer",
    "ArmClient",
    "ArmError",
    "NoSystem",
    "OpenError",
    "Reader",
    "Rejected",
    "RootError",
    "service_name",
]
