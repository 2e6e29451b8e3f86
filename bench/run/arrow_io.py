"""Arrow tables of a run: the column types, the schema of a kind of rows, text columns made fast, and how
parquet files are written (``results`` holds the schemas and the files)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

_ARROW = {"str": pa.string(), "int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_()}


def arrow_schema(columns: dict[str, str]) -> pa.Schema:
    return pa.schema([(name, _ARROW[kind]) for name, kind in columns.items()])


def repeated_text(value: str, n: int) -> pa.Array:
    """A text column holding ``value`` n times (the set, the method, its key of a piece)."""
    return pa.repeat(pa.scalar(value, type=pa.string()), n)


def text_array(values, n: int) -> pa.Array:
    """A text column; one value repeated (the set, the method, its key of a piece) is repeated in arrow,
    several times faster than converting the same Python string n times; an arrow text array is taken as
    it is."""
    if isinstance(values, pa.Array) and values.type == pa.string() and len(values) == n:
        return values
    if n and isinstance(values, np.ndarray) and values.dtype == object:
        first = values[0]
        if type(first) is str and (values == first).all():
            return pa.repeat(pa.scalar(first, type=pa.string()), n)
    return pa.array(values, type=pa.string())


def parquet_options(schema: pa.Schema) -> dict:
    """How the run's parquet files are written: dictionary encoding for the text columns only (a float column
    almost never repeats, and trying costs three times the write) and snappy compression."""
    text = [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    return {"use_dictionary": text, "compression": "snappy"}
