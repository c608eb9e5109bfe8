"""A loop that runs in a daemon thread: start, stop, context manager, error kept.

The plant (:class:`sim_bridge.bridge.SimBridge`) and the link-fault proxy
(:class:`sim_bridge.faultproxy.FaultProxy`) both open sockets, run a select loop until a stop
event is set and close the sockets afterwards; this is that shared lifecycle.  A subclass
defines ``open()``, ``close()`` and ``_run_loop(stop)`` and calls ``_init_background()`` in its
constructor.
"""

from __future__ import annotations

import logging
import threading
from typing import Self

log = logging.getLogger(__name__)


class BackgroundLoop:
    """:meth:`start` opens and runs ``_run_loop`` in a daemon thread; :meth:`stop` ends it."""

    #: name of the thread (and of the loop in the log when it dies)
    thread_name = "background-loop"

    def _init_background(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None    # what ended the loop thread, if it died

    def open(self) -> None:
        """Bind the sockets (the subclass's)."""
        raise NotImplementedError

    def close(self) -> None:
        """Close the sockets (the subclass's)."""
        raise NotImplementedError

    def _run_loop(self, stop: threading.Event) -> None:
        raise NotImplementedError

    def start(self) -> Self:
        """Open the sockets and run the loop in a background thread."""
        self.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._thread_main, name=self.thread_name,
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop thread and close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _thread_main(self) -> None:
        try:
            self._run_loop(self._stop)
        except BaseException as err:                    # noqa: BLE001 - surfaced via .error
            self.error = err
            log.exception("%s loop died", self.thread_name)
