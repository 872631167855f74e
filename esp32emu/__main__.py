"""``python -m esp32emu``: the same as the ``esp32emu`` command."""

from esp32emu.launch import main

raise SystemExit(main())
