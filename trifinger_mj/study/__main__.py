from trifinger_mj.study.cli import main

raise SystemExit(main())
