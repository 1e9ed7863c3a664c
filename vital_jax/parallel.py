"""Devices: one `Mesh` over all of them with a `data` axis, and the two placements the programs use.

JAX is the distributed engine: a program is written for one batch, its inputs are placed on the mesh
(parameters, optimiser state and the on-device dataset replicated; a batch split along `data`), and XLA's
SPMD partitioner inserts the collectives (the gradient's all-reduce). No pmap, one code path: one device is
the mesh of size 1, where every placement here is the identity.

Random numbers do not depend on the placement (JAX's partitionable threefry, the default since 0.5), so a
step on N devices computes the step on one, up to the order of floating-point sums.
"""

from __future__ import annotations

import functools

import jax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

DATA = "data"


@functools.cache
def mesh() -> Mesh:
    """All devices (of every process) on one `data` axis, an Auto axis: the programs say where a batch is split
    (`shard_batch`) and XLA's partitioner propagates the rest, as for a program written for one device."""
    return jax.make_mesh((jax.device_count(),), (DATA,), axis_types=(jax.sharding.AxisType.Auto,))


def replicated() -> NamedSharding:
    return NamedSharding(mesh(), P())


def batch_sharded() -> NamedSharding:
    """Leading axis split over `data`."""
    return NamedSharding(mesh(), P(DATA))


def replicate(tree):
    """Places every leaf of `tree` whole on every device (host arrays or arrays on one device)."""
    return jax.device_put(tree, replicated())


def check_divisible(name: str, size: int) -> None:
    """A batch split over the mesh must divide evenly: a ValueError naming `name` if it does not."""
    devices = mesh().size
    if size % devices:
        raise ValueError(f"{name} {size} does not split over {devices} devices: make it a multiple of {devices}")


def shard_batch(tree):
    """Inside a jit-compiled program: constrains every leaf's leading (batch) axis to be split over `data`."""
    return jax.lax.with_sharding_constraint(tree, batch_sharded())
