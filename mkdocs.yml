# The documentation site: `.venv/bin/mkdocs serve` (http://127.0.0.1:8000/, live reload) or
# `.venv/bin/mkdocs build --strict` (into site/).  Offline: no web fonts, no CDN scripts
# (tests/test_docs_site.py builds it strictly and checks that no page loads anything from another host).
site_name: Qball-X4 ground control station and simulator
site_description: A lab tool for the Quanser Qball-X4 quadrotor flown indoors under Optitrack motion capture
docs_dir: docs
site_dir: site
dev_addr: 127.0.0.1:8001      # beside `qball serve` on 8000
use_directory_urls: false       # the built site opens from the file system too (file://.../site/index.html)
strict: true
exclude_docs: |
  *.py
  /hooks/
  __pycache__/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  font: false                   # no Google Fonts: the system's fonts (the lab has no internet)
  features:
    - navigation.tabs
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: light mode}

hooks:
  - docs/hooks/cli_reference.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - griffe_pydantic: {schema: false}    # pydantic models: their fields, types, defaults and validators
            docstring_style: numpy
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details

nav:                            # one tab per top-level entry; the command pages are added by docs/hooks/cli_reference.py
  - Guide:
      - Getting started: index.md
      - The console: console.md
      - The station and its safety: station.md
      - The lab set-up: lab.md
      - Campaigns: campaigns.md
      - Frames, units, recordings: concepts.md
      - Code layout: layout.md
  - Commands:
      - commands/index.md
  - Extending:
      - A hidden-physics effect: extending/effect.md
      - An airframe: extending/airframe.md
      - A mission kind: extending/mission-kind.md
      - A vehicle: extending/vehicle.md
      - A flight-log reader: extending/reader.md
  - Specifications:
      - Vehicle model: spec/model.md
      - Guidance, navigation and control: spec/gnc.md
      - IDVD planner: spec/idvd.md
      - Motion-capture DOP: spec/dop.md
      - Diagnosis: spec/diagnosis.md
      - QuaRC link: spec/link.md
      - Recording format: spec/recording.md
      - Console: spec/console.md
  - Experiments:
      - experiments/index.md
      - Simulator and physics: experiments/simulator.md
      - Control and tuning: experiments/control.md
      - IDVD planning: experiments/idvd.md
      - DOP and cameras: experiments/dop.md
      - Diagnosis and identification: experiments/diagnosis.md
      - Real Crazyflie flights: experiments/real-flights.md
      - Link and safety: experiments/link-safety.md
      - Station and console: experiments/station.md
      - Speed: experiments/speed.md
      - Campaigns: experiments/campaigns.md
  - API reference:
      - api/index.md
      - sim.flight: api/flight.md
      - sim.dynamics: api/dynamics.md
      - sim.airframe: api/airframe.md
      - sim.layout: api/layout.md
      - sim.config: api/config.md
      - sim.effects: api/effects.md
      - sim.diagnosis: api/diagnosis.md
      - sim.mission: api/mission.md
      - sim.planning: api/planning.md
      - sim.flightspec and sim.lockstep: api/flightspec.md
      - sim.readers and sim.recording: api/recording.md
      - backend (station): api/backend.md

extra:
  generator: false              # no "Made with Material" footer link
