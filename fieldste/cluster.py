"""Evaluation episodes as Ray tasks (the ``cluster`` extra: ``pip install 'fieldste[cluster]'``; never on the robot).

:func:`ray_map_chunks` is the Ray counterpart of the local process pool in :func:`fieldste.evaluate.evaluate`: the
same chunks (a few episodes each, so that scheduling costs little next to an episode) go to Ray tasks of one CPU
each, and come back as they finish; the caller sorts them by episode index, so the JSON is the one of a local run
with the same seed, timings aside.

What a worker needs arrives with the task: the environment as its loaded config (a YAML path on the driver's
machine need not exist on the nodes) and an ONNX model as bytes, written once per node to a file named by its
SHA-256. The nodes must run the same fieldste code as the driver: each chunk returns a fingerprint of the fieldste
package source (:func:`code_fingerprint`) and a mismatch stops the run with :class:`ClusterError`.

``address`` is what ``ray.init`` takes: ``auto`` (the cluster started on this machine with ``ray start``, or the
one ``RAY_ADDRESS`` names), ``HOST:PORT`` of a head node's GCS, or ``ray://HOST:10001`` (Ray Client).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import socket
import tempfile
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import fieldste

ONNX_PREFIX = "onnx:"
INSTALL_HINT = "pip install 'fieldste[cluster]' (Ray; Python >= 3.10)"


class ClusterError(RuntimeError):
    """Ray is missing, the cluster cannot be reached, or a node runs other code (the message says which)."""


def import_ray():
    """The ``ray`` module, or :class:`ClusterError` saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ClusterError(f"--ray needs Ray: {INSTALL_HINT} ({exc})") from None
    return ray


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) over the fieldste package's Python sources and embedded configs, by relative path:
    two processes with the same value compute the same episodes."""
    root = Path(fieldste.__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(list(root.rglob("*.py")) + list(root.rglob("*.yaml"))):
        if "__pycache__" in p.parts:
            continue
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _first_line(exc: BaseException, limit: int = 400) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:limit] if text else type(exc).__name__


def _split_host_port(address: str) -> Tuple[str, int]:
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ClusterError(f"--ray {address}: expected HOST:PORT (the head node's GCS, port 6379 unless "
                           f"`ray start --head --port` said otherwise), ray://HOST:PORT or auto")
    return host.strip("[]"), int(port)


def _probe(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast where ``ray.init`` would retry for ever: resolve ``auto`` as Ray does, then one TCP connect to
    the GCS. A Ray Client address (``ray://``) is left to Ray."""
    if "://" in address:
        return
    ray = import_ray()
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address_or_die
        except ImportError:  # pragma: no cover - a Ray without this helper: leave the look-up to ray.init
            return
        try:
            address = canonicalize_bootstrap_address_or_die("auto")
        except ConnectionError:
            raise ClusterError("--ray auto: no Ray cluster was started on this machine (and RAY_ADDRESS is not "
                               "set); start one with `ray start --head`, or give the head's HOST:PORT") from None
        del ray
    host, port = _split_host_port(address)
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        raise ClusterError(f"--ray {address}: no Ray head answers there ({exc.strerror or exc}); start one with "
                           f"`ray start --head --port {port}` (and `ray start --address {host}:{port}` on the "
                           f"other nodes)") from None


@contextlib.contextmanager
def connected(address: str) -> Iterator[Any]:
    """``ray`` connected to the cluster at ``address`` for the duration of the block. A connection that already
    exists in this process is reused (and left open); one made here is closed at the end."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    _probe(address)
    try:
        ray.init(address=address, log_to_driver=False, logging_level="WARNING", configure_logging=True)
    except Exception as exc:  # ray raises ConnectionError, AuthenticationError, ValueError... with long messages
        raise ClusterError(f"--ray {address}: cannot connect: {type(exc).__name__}: {_first_line(exc)}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _local_model_file(blob: bytes) -> str:
    """``blob`` as a file on this node (once: named by its hash, written atomically)."""
    digest = hashlib.sha256(blob).hexdigest()
    folder = Path(tempfile.gettempdir()) / "fieldste-models"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{digest}.onnx"
    if not path.is_file() or path.stat().st_size != len(blob):
        tmp = folder / f"{digest}.{os.getpid()}.tmp"
        tmp.write_bytes(blob)
        os.replace(tmp, path)
    return str(path)


def _remote_chunk(run_chunk: Callable[[tuple], List[Dict]], args: tuple, model: Optional[bytes]
                  ) -> Tuple[str, List[Dict]]:
    """Body of a Ray task: one chunk of episodes; with the code fingerprint of the worker."""
    if model is not None:
        env, _policy, kwargs, seed, items = args
        args = (env, ONNX_PREFIX + _local_model_file(model), kwargs, seed, items)
    return code_fingerprint(), run_chunk(args)


def ray_map_chunks(address: str, run_chunk: Callable[[tuple], List[Dict]], chunks: Sequence[tuple]
                   ) -> Iterator[List[Dict]]:
    """Yield ``run_chunk(c)`` for every chunk ``c = (env, policy, policy_kwargs, seed, items)``, computed as Ray
    tasks on the cluster at ``address``, in the order they finish. ``env`` should be a loaded config (paths are
    not shipped); an ``onnx:PATH`` policy is read here and shipped as bytes. Stopping early (an error, Ctrl-C)
    cancels the tasks still pending."""
    model = None
    if chunks and str(chunks[0][1]).startswith(ONNX_PREFIX):
        path = Path(str(chunks[0][1])[len(ONNX_PREFIX):])
        try:
            model = path.read_bytes()
        except OSError as exc:
            raise FileNotFoundError(f"ONNX model {path}: {exc.strerror or exc}") from None
    mine = code_fingerprint()
    with connected(address) as ray:
        task = ray.remote(num_cpus=1, max_retries=3)(_remote_chunk)
        model_ref = ray.put(model)  # once in the object store, not once per task
        pending = [task.remote(run_chunk, c, model_ref) for c in chunks]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                try:
                    theirs, results = ray.get(done[0])
                except ray.exceptions.RayTaskError as exc:  # the episode code raised: that error, as is
                    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                    if isinstance(cause, (ModuleNotFoundError, ImportError)):
                        raise ClusterError(f"--ray {address}: a node cannot import fieldste ({cause}); install "
                                           f"the same fieldste on every node") from None
                    raise cause from None
                except ray.exceptions.RayError as exc:  # a worker that cannot start, a node lost for good...
                    raise ClusterError(f"--ray {address}: {type(exc).__name__}: {_first_line(exc)}") from None
                if theirs != mine:
                    raise ClusterError(f"--ray {address}: a node runs other fieldste code (fingerprint {theirs}, "
                                       f"this machine {mine}); install the same version on every node")
                yield results
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)


__all__ = ["ClusterError", "connected", "ray_map_chunks", "code_fingerprint", "import_ray"]
