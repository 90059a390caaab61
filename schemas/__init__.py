"""Message contracts: one JSON Schema per message (``*.json`` here) and the key registry.

The JSON files are the single source of truth for code, validation and logs; ``registry``
is the one place that spells a key expression.
"""

from schemas.registry import ALIVE, TOPICS, Topic, load_schema, schema_names

__all__ = ["ALIVE", "TOPICS", "Topic", "load_schema", "schema_names"]
