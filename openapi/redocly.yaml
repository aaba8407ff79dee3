# redocly lint's configuration (scripts/openapi-clients): the recommended ruleset with every
# warning an error — the document must lint clean, not merely valid.
extends:
  - recommended-strict
