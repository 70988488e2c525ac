from arcloop.cli import main

raise SystemExit(main())
