"""Rewrite the parameter tables of docs/parameters.md from the spec tables (the test suite
checks them).

Run from the repository root: ``.venv/bin/python docs/update_parameter_tables.py``.
"""

from pathlib import Path

from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS
from flexlink_msgs_py.params import markdown_table
from flexlink_plant.params import PLANT_SPECS

PAGE = Path(__file__).resolve().parent / 'parameters.md'
TABLES = {'plant': PLANT_SPECS, 'controller': CONTROLLER_NODE_SPECS}
END = '<!-- end of table -->'


def main():
    text = PAGE.read_text()
    for marker, specs in TABLES.items():
        begin = f'<!-- parameter table: {marker} (generated: tests check it) -->\n'
        head, rest = text.split(begin, 1)
        text = head + begin + markdown_table(specs) + END + rest.split(END, 1)[1]
    PAGE.write_text(text)


if __name__ == '__main__':
    main()
