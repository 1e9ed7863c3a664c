"""Devices: one `Mesh` over all of them with a `data` axis, the placements the programs use, several processes.

JAX is the distributed engine: a program is written for one batch, its inputs are placed on the mesh
(parameters, optimiser state and the on-device dataset replicated; a batch split along `data`), and XLA's
SPMD partitioner inserts the collectives (the gradient's all-reduce). No pmap, one code path: one device is
the mesh of size 1, where every placement here is the identity.

Random numbers do not depend on the placement (JAX's partitionable threefry, the default since 0.5), so a
step on N devices computes the step on one, up to the order of floating-point sums.

Simulated worlds are the exception to "XLA partitions it": their physics and renderer are host callbacks and
Warp FFI calls, which the partitioner cannot split (a side-effecting custom call under automatic sharding is
refused; a host callback would run once, on the first device, with every world). `split` runs such a batch
program per device on that device's worlds (`jax.shard_map`), so a host callback receives its device's slice
(in a multi-process run, the worlds of its own process), and `on_first_device` runs the one piece that keeps a
single copy of its state for the whole batch (the Warp renderer's buffers and BVH) on the gathered batch.

Several processes (hosts) make one mesh after `initialize`: every process runs the same program on the same
global arrays, owns its devices' slices of a split batch (its worlds, its share of a learner batch), and
only the first (`is_main`) writes a run's files; Orbax writes each checkpoint once.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

DATA = "data"


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> None:
    """Joins a multi-process run (`jax.distributed.initialize`) when a coordinator address ("host:port") is
    given, here or as JAX_COORDINATOR_ADDRESS, with the process count and this process's index from the
    arguments or JAX_NUM_PROCESSES / JAX_PROCESS_ID; without one, a single process (nothing to do). Call it
    before anything touches a device. On CPUs the processes' collectives go through gloo."""
    coordinator = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    if not coordinator:
        return
    if num_processes is None and "JAX_NUM_PROCESSES" in os.environ:
        num_processes = int(os.environ["JAX_NUM_PROCESSES"])
    if process_id is None and "JAX_PROCESS_ID" in os.environ:
        process_id = int(os.environ["JAX_PROCESS_ID"])
    if num_processes is None or process_id is None:
        raise ValueError(f"coordinator {coordinator}: give the number of processes and this process's id "
                         "(--num-processes, --process-id, or JAX_NUM_PROCESSES, JAX_PROCESS_ID)")
    if not 0 <= process_id < num_processes:
        raise ValueError(f"process_id {process_id} is not in 0..{num_processes - 1}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # the default; collectives across processes
    jax.distributed.initialize(coordinator, num_processes, process_id)


def is_main() -> bool:
    """Whether this process writes the run's files and logs (the first process; the only one alone, asked
    without starting a backend)."""
    return not jax.distributed.is_initialized() or jax.process_index() == 0


@functools.cache
def mesh() -> Mesh:
    """All devices (of every process) on one `data` axis, an Auto axis: the programs say where a batch is split
    (`shard_batch`) and XLA's partitioner propagates the rest, as for a program written for one device."""
    return jax.make_mesh((jax.device_count(),), (DATA,), axis_types=(jax.sharding.AxisType.Auto,))


def local_device() -> jax.Device:
    """This process's first device: where a process puts the arrays it builds for itself, such as an MJX model
    (`mjx.put_model`, `mjx.make_data`: their default is the first of every process's devices, `jax.devices()[0]`
    or the first CUDA or CPU one for Warp, which belongs to the first process; another process cannot compile
    a program that closes over an array there). On one process, the default device."""
    return jax.local_devices()[0]


def stack_seeds(trees: list):
    """Independent runs' trees (states, frozen bases, replays) on a leading seed axis, for programs vmapped over
    seeds."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def seed_slice(tree, index: int):
    """The tree of the run at `index` on the seed axis of a stacked tree."""
    return jax.tree.map(lambda leaf: leaf[index], tree)


def replicated() -> NamedSharding:
    return NamedSharding(mesh(), P())


def batch_sharded(axis: int = 0) -> NamedSharding:
    """Axis `axis` (default the leading one) split over `data`."""
    return NamedSharding(mesh(), P(*(None,) * axis, DATA))


def replicate(tree):
    """Places every leaf of `tree` whole on every device (host arrays or arrays on one device)."""
    return jax.device_put(tree, replicated())


def check_divisible(name: str, size: int) -> None:
    """A batch split over the mesh must divide evenly: a ValueError naming `name` if it does not."""
    devices = mesh().size
    if size % devices:
        raise ValueError(f"{name} {size} does not split over {devices} devices: make it a multiple of {devices}")


def split(fn):
    """`fn` over a batch (a leading batch axis on every input and output leaf), run by each device on its slice
    of the batch (`jax.shard_map` over `data`): the identity on one device."""
    return jax.shard_map(fn, mesh=mesh(), in_specs=P(DATA), out_specs=P(DATA), check_vma=False)


def on_first_device(fn, tree):
    """Inside `split`: `fn` of the whole batch (every device's `tree` gathered), computed by the mesh's first
    device alone; returns this device's slice of the result. For a batch program with one copy of its state
    for the whole batch, which concurrent per-device calls would race on."""
    devices = mesh().size
    whole = jax.tree.map(lambda x: jax.lax.all_gather(x, DATA, tiled=True) if x.size else
                         jnp.zeros((devices * x.shape[0],) + x.shape[1:], x.dtype), tree)  # empty: nothing to send
    shapes = jax.eval_shape(fn, whole)
    out = jax.lax.cond(jax.lax.axis_index(DATA) == 0, fn,
                       lambda _: jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes), whole)
    return jax.lax.psum_scatter(out, DATA, scatter_dimension=0, tiled=True)  # the first device's, sliced


def shard_batch(tree):
    """Inside a jit-compiled program: constrains every leaf's leading (batch) axis to be split over `data`."""
    return jax.lax.with_sharding_constraint(tree, batch_sharded())
