"""glTF binary: reader.py reads other tools' .glb, .vrm and .vrma; writer.py writes .glb (with the
body mesh) and VRM animations (.vrma)."""
