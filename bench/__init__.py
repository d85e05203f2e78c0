

def write_json(path, doc) -> None:
    """Write a benchmark's result (``--json PATH``), creating the directory."""
    import json
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2))
