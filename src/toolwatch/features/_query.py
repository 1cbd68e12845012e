"""Row conditions on a feature table's metadata: name the empty or unknown column.

``train --train-where "layer <= 2"`` on a table whose recordings said nothing about
their layer used to fail with "not a condition on each row"; :func:`check_query`
finds the columns a condition uses and says which one is empty and how to fill it.
"""

from __future__ import annotations

import ast
import difflib
import os
from pathlib import Path
from typing import TYPE_CHECKING

from toolwatch._errors import DataError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["check_query", "check_query_columns", "query_columns"]

#: How to give a column its values, by column.
_FILL = {
    "wear": "--wear-log WEAR.csv (file,wear_um or time,wear_um) or a wear_um column of "
            "--manifest",
}
_FILL_DEFAULT = ("--manifest FILE.csv (columns file,tool,layer,round,wear_um) or "
                 "--meta-from-name '{tool}_L{layer}_R{round}.tdms'")


def query_columns(where: str) -> list[str] | None:
    """The names a pandas query expression reads, in order; None if it is not Python.

    Function names (``abs(x)``) and attributes (``x.str``) are not columns; ``@local``
    variables or backquoted names make it unparsable here (None: not checked).
    """
    try:
        tree = ast.parse(where.strip(), mode="eval")
    except SyntaxError:
        return None
    called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and id(node) not in called and node.id not in names:
            names.append(node.id)
    return names


def check_query_columns(meta: pd.DataFrame, where: str, option: str = "--train-where",
                        table: str = "the feature table") -> None:
    """A one-line DataError when ``where`` reads a column that is empty or absent.

    Parameters
    ----------
    meta : DataFrame
        The table's metadata columns (only those ``where`` names are needed).
    where : str
        A :meth:`pandas.DataFrame.query` expression.
    option : str
        The option it came from, for the message.
    table : str
        The table's name, for the message.
    """
    names = query_columns(where)
    if names is None:
        return
    columns = [str(c) for c in meta.columns]
    for name in names:
        if name not in columns:
            near = difflib.get_close_matches(name, columns, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise DataError(f"cannot evaluate where-expression {where!r} ({option}): "
                            f"{name!r} is not a column of {table}; {hint}use the columns "
                            f"{', '.join(columns)}")
        if bool(meta[name].isna().all()):
            raise DataError(f"{option} {where!r} uses the column {name!r}, which is empty "
                            f"in {table} (no recording gave its {name}); fill it when "
                            f"extracting, with {_FILL.get(name, _FILL_DEFAULT)}")


def check_query(path: str | os.PathLike[str], where: str | None,
                option: str = "--train-where") -> None:
    """:func:`check_query_columns` on a feature table file, reading only those columns."""
    if not where:
        return
    import pandas as pd
    import pyarrow.parquet as pq

    from toolwatch.features._table import read_features_config

    doc = read_features_config(path)  # a one-line error if it is not a feature table
    names = query_columns(where)
    if names is None:
        return
    schema = pq.read_schema(path)
    meta_cols = [c for c in schema.names if c not in set(doc.get("names") or [])]
    wanted = [c for c in names if c in meta_cols]
    meta = pq.read_table(path, columns=wanted).to_pandas() if wanted else pd.DataFrame()
    for c in meta_cols:  # the absent check needs every column name, not the values
        if c not in meta.columns:
            meta[c] = pd.Series(dtype=object)
    meta = meta[meta_cols] if wanted else pd.DataFrame(columns=meta_cols)
    check_query_columns(meta, where, option, Path(path).name)
