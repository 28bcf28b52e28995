from gpgpu.cli import main

raise SystemExit(main())
