"""Readers of raw recordings and converters into LeRobot datasets (imported as `gfvla_conversion`).

Rooms by job; each imports only the rooms below it (`tests/test_architecture.py` checks it):

    cli, commands, push_command    the `gfvla` subcommands (the door: nothing below imports them)
    hub/              where a dataset argument points (folder or Hub repo), the dataset card, `gfvla push`
    run/              one conversion run: options and run spec, sources and pre-scan, chunks, finish, executors
    check/            `gfvla validate` and `gfvla score`: findings about a finished dataset
    write/            episode rows, the enriched dataset writer, video encoding, patches to finalized datasets
    readers/          demo folders and ROS 2 bags -> `SourceEpisode`, topic maps, alignment, the time base
    perception/       perception back-ends for demonstrations and their quality against ground truth
    lerobot_changes/  every change gfvla makes to LeRobot's (and PIL's, torchvision's, transformers') behaviour
    common/           what every room shares: the episode type, the dataset schema, errors, small file helpers
"""
