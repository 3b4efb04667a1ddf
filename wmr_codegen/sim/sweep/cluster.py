"""The sweep's chunks on a Dask cluster: a LocalCluster of worker processes, or a running scheduler."""
from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator

from wmr_codegen.errors import InputError

# How long --scheduler may take to answer. Dask's own default is 30 s; a wrong address should
# cost a few seconds, and a scheduler that is up answers in milliseconds.
CONNECT_TIMEOUT_S = 5.0


def _require_dask() -> None:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise InputError("command line", "--workers/--scheduler", "needs dask.distributed: pip install \"wmr-codegen[cluster]\"") from None


@contextlib.contextmanager
def _dask_client(workers: int | None, scheduler: str | None) -> Iterator:
    """A Client of the cluster at `scheduler`, or of a new LocalCluster of `workers` processes."""
    _require_dask()
    from dask.distributed import Client, LocalCluster

    cluster, scratch = None, None
    if scheduler is None:
        # The workers' scratch space in a directory of our own, removed with the cluster (Dask's
        # default, $TMPDIR/dask-scratch-space, stays behind).
        import dask

        scratch = tempfile.TemporaryDirectory(prefix="wmr-dask-")
        with dask.config.set({"temporary-directory": scratch.name}):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   local_directory=scratch.name)
            client = Client(cluster)
    else:
        client = _connect(scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        if scratch is not None:
            scratch.cleanup()


def _connect(address: str):
    """A Client of the scheduler at `address`, or one line naming --scheduler within CONNECT_TIMEOUT_S."""
    from dask.distributed import Client
    from distributed.comm import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    def refused(why: str) -> InputError:
        return InputError("command line", "--scheduler", why)

    try:  # Dask's own parsing, so that what it accepts is accepted ("HOST:PORT" means tcp)
        scheme, loc = parse_address(address, strict=False)
        get_backend(scheme)
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, port = parse_host_port(loc)
            if not host or not 0 < port < 65536:
                raise ValueError("no host" if not host else f"port {port} is not in 1 ... 65535")
    except (ValueError, TypeError) as exc:
        raise refused(f"{address!r} is not a Dask scheduler address ({exc}); give tcp://HOST:PORT") from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S)
    except OSError:  # a timeout, and a host name that does not resolve
        raise refused(f"no Dask scheduler answered at {address} within {CONNECT_TIMEOUT_S:g} s; is it running?") from None
    except (ValueError, TypeError) as exc:  # a scheme that needs what is not configured (tls without a context)
        raise refused(f"cannot connect to {address} ({exc})") from None


def _run_dask(pending: list, finished, client, run_chunk) -> None:
    """Chunks (sweep.run.ChunkTask) as Dask tasks on `client`'s cluster, each run by `run_chunk` (the
    sweep's, passed in: this module stays below the one that runs the sweep) and saved as soon as it is done."""
    from dask.distributed import as_completed

    by_key, futures = {}, []
    try:
        for t in pending:
            f = client.submit(run_chunk, t, pure=False)
            by_key[f.key] = t
            futures.append(f)
        for f in as_completed(futures):
            result = f.result()
            futures.remove(f)
            f.release()  # the cluster forgets it: a worker lost later must not make it compute this chunk again
            finished(by_key[f.key], result)
    except BaseException:
        client.cancel(futures)  # an interrupt: what is saved stays saved, the rest is not run
        raise
