"""A real multi-node Ray cluster on this machine, every node on 127.0.0.1: a head and
camera nodes, each declaring its cameras' ``camera:NAME`` resources (runtime/ray_runner.py).
For the tests and ``blobmocap bench pipeline --runner ray``; a studio starts its nodes with
``ray start`` (README, "Several machines").

Each node is its own raylet, object store and worker processes (Ray's
``ray.cluster_utils.Cluster``, which starts them as ``ray start`` does); a node can be
removed (its processes killed, as when a machine fails) and added again.

``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` is what keeps Ray's node address and every
listener on loopback here (``ray start --node-ip-address 127.0.0.1`` alone is replaced by
the machine's external address, and the servers then listen on all interfaces); it also
makes ``ray start`` refuse to join a second node, which is why the nodes are started
through ``Cluster``. Ray is imported only after it is set: call :func:`loopback_env`
before anything imports ``ray``.
"""

from __future__ import annotations

import os
import secrets

__all__ = ["LoopbackCluster", "loopback_env"]


def loopback_env() -> None:
    """The environment that keeps a Ray cluster of this machine on 127.0.0.1, with its own
    authentication token (not the user's ``~/.ray/auth_token``)."""
    import sys  # noqa: PLC0415

    if "ray" in sys.modules:
        from ray._private import ray_constants  # noqa: PLC0415

        if ray_constants.ENABLE_RAY_CLUSTER:
            raise RuntimeError("ray was imported before loopback_env(): its nodes would take the machine's "
                               "external address and listen on every interface")
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ.setdefault("RAY_AUTH_MODE", "token")
    os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))


class LoopbackCluster:
    """``head_cameras`` / ``node_cameras``: the camera names each node declares.

    >>> cluster = LoopbackCluster(head_cameras=["cam_1"], node_cameras=[["cam_2"]])
    >>> cluster.address        # for ray.init / blobmocap live --ray
    >>> cluster.remove_node(0); cluster.add_node(["cam_2"])
    >>> cluster.shutdown()
    """

    def __init__(self, head_cameras=(), node_cameras=(), cpus_per_node: int = 1) -> None:
        loopback_env()
        from ray.cluster_utils import Cluster  # noqa: PLC0415

        self.cpus = cpus_per_node
        self._cluster = Cluster(initialize_head=True, head_node_args={
            "num_cpus": cpus_per_node, "resources": _resources(head_cameras), "include_dashboard": False})
        self.nodes = [self.add_node(cams) for cams in node_cameras]

    @property
    def address(self) -> str:
        return self._cluster.address

    def add_node(self, cameras):
        node = self._cluster.add_node(num_cpus=self.cpus, resources=_resources(cameras))
        self._cluster.wait_for_nodes()
        return node

    def remove_node(self, node) -> None:
        """Kill the node's processes, as when its machine fails."""
        self._cluster.remove_node(node, allow_graceful=False)

    def shutdown(self) -> None:
        import ray  # noqa: PLC0415

        if ray.is_initialized():
            ray.shutdown()
        self._cluster.shutdown()


def _resources(cameras) -> dict:
    from blobmocap.runtime.ray_runner import CAMERA_RESOURCE  # noqa: PLC0415

    return {CAMERA_RESOURCE.format(c): 1 for c in cameras}
