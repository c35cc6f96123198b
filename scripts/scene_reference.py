"""Write docs/reference/scenes.md from the scene schema (run after changing
netdsl/scene/schema.py; tests/test_scene.py fails while the file is stale)."""

from pathlib import Path

from netdsl.scene.reference import markdown

TARGET = Path(__file__).resolve().parents[1] / "docs" / "reference" / "scenes.md"

if __name__ == "__main__":
    TARGET.parent.mkdir(parents=True, exist_ok=True)
    TARGET.write_text(markdown(), encoding="utf-8")
    print(f"wrote {TARGET}")
