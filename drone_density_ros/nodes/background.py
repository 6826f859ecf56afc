"""An rclpy node spun in a background thread of the calling process: for tools and tests that listen to a running
graph while they do other work (``bench_graph --only interop``, the test suite's probes).

Its own rclpy context (so several can live in one process, and ``rclpy.init`` elsewhere is untouched), no
command-line arguments, no signal handlers (the caller's Ctrl-C stays the caller's).
"""

from __future__ import annotations

import threading

__all__ = ['BackgroundNode']


class BackgroundNode:
    """A node ``name`` in its own context, spun every 50 ms in a daemon thread until :meth:`close`.

    Parameters
    ----------
    name : str
        The node's name.
    use_sim_time : bool
        Whether the node's clock follows /clock.
    domain_id : int or None
        The DDS domain; None: ``ROS_DOMAIN_ID``.
    """

    def __init__(self, name: str, use_sim_time: bool = False, domain_id: int | None = None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
        self.node = rclpy.create_node(name, context=self.context,
                                      parameter_overrides=[Parameter('use_sim_time', value=use_sim_time)])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Stop spinning, destroy the node, shut the context down."""
        import rclpy

        self._stop = True
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
