"""YAML read with the line of every mapping, key and list item, for errors that name the line."""

from __future__ import annotations

from mobitasc.settings_file import StrictLoader


class LineLoader(StrictLoader):
    """The strict loader, keeping each mapping's and each key's line."""

    def construct_mapping(self, node, deep=False):
        mapping = Located(super().construct_mapping(node, deep=True))
        mapping.line = node.start_mark.line + 1
        mapping.lines = {
            self.construct_object(key, deep=True): key.start_mark.line + 1
            for key, _ in node.value
            if key.tag != "tag:yaml.org,2002:merge"
        }
        return mapping

    def construct_sequence(self, node, deep=False):
        sequence = LocatedList(super().construct_sequence(node, deep=True))
        sequence.line = node.start_mark.line + 1
        sequence.lines = [item.start_mark.line + 1 for item in node.value]
        return sequence


LineLoader.add_constructor("tag:yaml.org,2002:map", LineLoader.construct_mapping)
LineLoader.add_constructor("tag:yaml.org,2002:seq", LineLoader.construct_sequence)


class Located(dict):
    line = 0
    lines: dict = {}


class LocatedList(list):
    line = 0
    lines: list = []
