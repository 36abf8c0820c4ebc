"""JSON Schemas of every message type: the single source of truth for the wire format."""
