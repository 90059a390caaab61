from usv.cli import main

raise SystemExit(main())
