"""An asyncio wrapper over one Zenoh session per process.

Zenoh calls back on its own threads; every callback here hands its data to the event loop
with ``call_soon_threadsafe`` and is a no-op once the loop or the bus is closed, so no
callback ever runs into a closed loop. :meth:`Bus.close` undeclares everything it declared
and then closes the session, so the interpreter never hangs at exit.

Subscriptions have bounded queues; when one is full the **oldest** sample is dropped and
counted (``Subscription.dropped``): a slow consumer sees the newest data, the network and
the other subscribers never wait for it.

Modules: :mod:`~commcp_runtime.bus.session` (:class:`Bus`: open, close),
:mod:`~commcp_runtime.bus.pubsub`, :mod:`~commcp_runtime.bus.queries`,
:mod:`~commcp_runtime.bus.liveliness`, :mod:`~commcp_runtime.bus.opening`; the session's
configuration is :class:`~commcp_runtime.config.bus.BusConfig` (the run's ``[bus]``).
"""

from commcp_runtime.bus.liveliness import MemberEvent, MembershipWatcher
from commcp_runtime.bus.opening import clear_stale_socket
from commcp_runtime.bus.pubsub import Sample, Subscription
from commcp_runtime.bus.queries import QueryHandler, Reply
from commcp_runtime.bus.session import Bus
from commcp_runtime.config.bus import CONNECT_RETRY, UNIX_PATH_MAX, UNIXSOCK, BusConfig, unix_socket_path

__all__ = [
    "CONNECT_RETRY",
    "UNIXSOCK",
    "UNIX_PATH_MAX",
    "Bus",
    "BusConfig",
    "MemberEvent",
    "MembershipWatcher",
    "QueryHandler",
    "Reply",
    "Sample",
    "Subscription",
    "clear_stale_socket",
    "unix_socket_path",
]
