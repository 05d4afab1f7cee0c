"""`--entities FILE`: a roster given by the user instead of the pre-scan's union of the sources' entities."""

from __future__ import annotations

from pathlib import Path

from gfvla_conversion.common import schema as S
from gfvla_data.errors import GfvlaError


def read_roster_file(path: Path) -> S.Roster:
    """`entities: {hands: [{name|id, label}], objects: [...]}` (a topic map's `entities:` with explicit
    objects also works), optionally `max_entities`."""
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise GfvlaError(
            f"{path}: cannot be read as YAML ({str(exc).splitlines()[0]}); fix the file"
        ) from None
    ents = (doc or {}).get("entities", doc) if isinstance(doc, dict) else None
    if (
        not isinstance(ents, dict)
        or not isinstance(ents.get("hands"), list)
        or not isinstance(ents.get("objects"), list)
    ):
        raise GfvlaError(
            f"{path}: needs 'entities: {{hands: [...], objects: [...]}}' (each item with a name and "
            "optional label)"
        )
    try:

        def items(lst, kind):
            return tuple(
                S.RosterEntity(
                    str(e.get("name", e.get("id"))) if isinstance(e, dict) else str(e),
                    kind,
                    str(e.get("label", kind if kind == "hand" else e.get("name", e.get("id"))))
                    if isinstance(e, dict)
                    else (kind if kind == "hand" else str(e)),
                )
                for e in lst
            )

        return S.Roster(
            items(ents["hands"], "hand"),
            items(ents["objects"], "object"),
            max_entities=ents.get("max_entities", (doc or {}).get("max_entities")),
        )
    except (AttributeError, TypeError) as exc:
        raise GfvlaError(
            f"{path}: an entity is malformed ({exc}); give each a name and optional label"
        ) from None
