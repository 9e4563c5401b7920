from ez3d.cli import main

raise SystemExit(main())
