"""Decoding Foxglove messages the way a third-party client does: from the schema it was given (a protobuf
FileDescriptorSet, or a JSON schema), with Google's protobuf runtime, never with the SDK that encoded them."""

from __future__ import annotations

import json
from typing import Any, Callable, Dict

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict


def protobuf_decoder(schema_name: str, file_descriptor_set: bytes) -> Callable[[bytes], Dict[str, Any]]:
    """A function bytes -> dict (protobuf's JSON mapping, field names as in the .proto) for message type
    ``schema_name`` described by ``file_descriptor_set``."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:                      # add each file after its dependencies
        progress = False
        for f in list(pending):
            try:
                pool.Add(f)
            except (TypeError, KeyError):
                continue
            pending.remove(f)
            progress = True
        if not progress:
            raise ValueError(f"unresolvable schema files: {[f.name for f in pending]}")
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))

    def decode(data: bytes) -> Dict[str, Any]:
        msg = cls.FromString(data)
        return MessageToDict(msg, preserving_proto_field_name=True, always_print_fields_with_no_presence=True)
    return decode


def json_decoder(schema: Dict[str, Any]) -> Callable[[bytes], Dict[str, Any]]:
    """A function bytes -> dict that checks the object against ``schema``'s ``required`` keys and the JSON
    types of its ``properties`` (null allowed for numbers: a non-finite value)."""
    types = {"number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,), "array": (list,),
             "object": (dict,)}

    def decode(data: bytes) -> Dict[str, Any]:
        doc = json.loads(data.decode("utf-8"))
        assert isinstance(doc, dict)
        missing = set(schema.get("required", ())) - set(doc)
        assert not missing, f"{schema.get('title')}: missing {sorted(missing)} in {doc}"
        for key, prop in schema["properties"].items():
            v = doc[key]
            if v is None and prop["type"] == "number":
                continue
            assert isinstance(v, types[prop["type"]]), f"{schema.get('title')}.{key}: {v!r} is not {prop['type']}"
            if prop["type"] in ("number", "integer"):
                assert not isinstance(v, bool), f"{key}: {v!r}"
            if "enum" in prop:
                assert v in prop["enum"], f"{key}: {v!r} not in {prop['enum']}"
        return doc
    return decode


def decoder_for(schema_name: str, schema_encoding: str, schema_data: bytes) -> Callable[[bytes], Dict[str, Any]]:
    if schema_encoding == "protobuf":
        return protobuf_decoder(schema_name, schema_data)
    if schema_encoding == "jsonschema":
        return json_decoder(json.loads(schema_data.decode("utf-8")))
    raise ValueError(f"unexpected schema encoding {schema_encoding!r}")


def warm_foxglove_runtime(fg) -> None:
    """Start and stop one server: the foxglove-sdk's runtime opens a process-wide socket pair the first time a
    server starts and keeps it for the life of the process, which the per-test port-leak guard would otherwise
    blame on the first test that starts one. Call it from a module-scoped fixture (before the guard looks)."""
    fg.start_server(host="127.0.0.1", port=0, context=fg.Context()).stop()
