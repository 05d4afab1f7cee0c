"""The `gfvla` command: a thin layer above gfvla's packages.

Each subcommand lives in a module exposing `add_parser(subparsers)`; the modules belong to the package that
does the work (`gfvla_conversion.cli`, `lerobot_env_gfvla.cli`, ...) or to `gfvla_cli.commands` for jobs that
span packages. Nothing below this package imports it.
"""
