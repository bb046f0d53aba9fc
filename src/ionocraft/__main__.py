from ionocraft.cli import main

raise SystemExit(main())
