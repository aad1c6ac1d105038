components:
  schemas:
    CacheStatus:
      description: Where a basis came from.
      enum:
      - hit
      - miss
      - shared
      - tier
      type: string
    CfmDiagnostics:
      description: Solver diagnostics of `POST /cfm`.
      properties:
        converged:
          description: Whether the solver stopped on a convergence test.
          type: boolean
        coupling_residual:
          description: '`‖C2 C1 − I‖_F` (null if not finite).'
          format: double
          type:
          - number
          - 'null'
        evaluations:
          description: Energy/gradient evaluations.
          minimum: 0
          type: integer
        grad_norm:
          description: Final gradient norm (null if not finite).
          format: double
          type:
          - number
          - 'null'
        iterations:
          description: NCG iterations.
          minimum: 0
          type: integer
        objective:
          description: Final energy (null if not finite).
          format: double
          type:
          - number
          - 'null'
      required:
      - iterations
      - evaluations
      - converged
      type: object
    CfmRequest:
      additionalProperties: false
      description: '`POST /cfm`.'
      properties:
        descriptors:
          $ref: '#/components/schemas/DescriptorSpec'
          description: Descriptors (default WKS with 100 energies).
        iterations:
          description: Largest number of NCG iterations (default 80).
          maximum: 100000
          minimum: 1
          type: integer
        k:
          description: |-
            Basis size on both shapes (default 30): at least 2 (the descriptors need an eigenvalue
            above zero), at most the server's `max_k` (default 300) and the smaller mesh's vertex
            count − 1.
          maximum: 1000
          minimum: 2
          type: integer
        mu1:
          description: Coupling weight μ1 (default 10).
          format: double
          minimum: 0
          type: number
        mu2:
          description: Funnel weight μ2 (default 0.01).
          format: double
          minimum: 0
          type: number
        source:
          description: Id of the stored source mesh X.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
        target:
          description: Id of the stored target mesh Y.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      required:
      - source
      - target
      type: object
    CfmResponse:
      description: Answer of `POST /cfm`.
      properties:
        c1:
          $ref: '#/components/schemas/Matrix'
          description: '`C1` (k_Y×k_X, source → target coefficients, unit-area bases).'
        c2:
          $ref: '#/components/schemas/Matrix'
          description: '`C2` (k_X×k_Y, target → source coefficients).'
        cache:
          $ref: '#/components/schemas/PairCache'
          description: Whether the bases came from the cache.
        descriptors:
          description: Descriptor columns used.
          minimum: 0
          type: integer
        diagnostics:
          $ref: '#/components/schemas/CfmDiagnostics'
          description: Solver diagnostics.
        k:
          description: Basis size.
          minimum: 0
          type: integer
        seconds:
          description: Wall-clock seconds spent on the request.
          format: double
          type: number
        source:
          description: Source id.
          type: string
        target:
          description: Target id.
          type: string
      required:
      - source
      - target
      - k
      - c1
      - c2
      - descriptors
      - diagnostics
      - cache
      - seconds
      type: object
    DescriptorKind:
      description: Descriptor family.
      enum:
      - wks
      - hks
      - shot
      type: string
    DescriptorSpec:
      additionalProperties: false
      description: Which descriptors drive the functional map.
      properties:
        count:
          description: Number of energies (WKS) or times (HKS), default 100 (ignored by SHOT).
          maximum: 1000
          minimum: 1
          type: integer
        kind:
          $ref: '#/components/schemas/DescriptorKind'
          description: Family (default `wks`).
        landmarks:
          description: Landmark pairs `[source_vertex, target_vertex]` (0-based)
          items:
            description: '`[source_vertex, target_vertex]`'
            items:
              description: A 0-based vertex index
              maximum: 4294967294
              minimum: 0
              type: integer
            maxItems: 2
            minItems: 2
            type: array
          type: array
      type: object
    EvaluateRequest:
      additionalProperties: false
      description: '`POST /evaluate`.'
      properties:
        rows:
          description: |-
            Score about this many truth rows, evenly spaced (every ⌈rows/N⌉-th); 0, the default,
            scores all. Each distinct true source vertex costs one heat solve.
          minimum: 0
          type: integer
        source:
          description: |-
            Id of the stored source mesh X: the errors are heat-method geodesic distances on it,
            divided by the square root of its area.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
        t_max:
          description: Largest threshold of the curve, in units of √area of the source (default 0.25).
          exclusiveMinimum: 0
          format: double
          maximum: 10
          type: number
        target_to_source:
          description: |-
            The map to score: for each target vertex, a source vertex (the `target_to_source` of a
            `/match` answer).
          items:
            format: int32
            minimum: 0
            type: integer
          minItems: 1
          type: array
        truth:
          description: |-
            The ground truth as the text of a truth file (0-based): lines
            `target_vertex source_vertex`, or exactly one source vertex per target vertex.
          minLength: 1
          type: string
      required:
      - source
      - target_to_source
      - truth
      type: object
    Evaluation:
      description: |-
        A point map scored against a ground truth: what `POST /evaluate` answers and the viewer
        draws. Non-finite values (a vertex in a component the true vertex is not in) are `null`.
      properties:
        auc:
          description: Area under the curve, normalised to [0, 1] (1 for a perfect map).
          format: double
          type: number
        curve:
          description: 'The Princeton curve: the share of rows with error at most each threshold.'
          items:
            format: double
            type: number
          type: array
        errors:
          description: Geodesic error of each row, `d_X(π_YX(y), x*) / √area_X`.
          items:
            format: double
            type:
            - number
            - 'null'
          type: array
        mean:
          description: Mean of `errors`.
          format: double
          type:
          - number
          - 'null'
        rows:
          description: The target vertex of each ground-truth row, in the truth's order.
          items:
            minimum: 0
            type: integer
          type: array
        t_max:
          description: Largest threshold of the curve, in units of √area_X.
          format: double
          type: number
        thresholds:
          description: Thresholds of the curve, `t_max · i / (steps − 1)`.
          items:
            format: double
            type: number
          type: array
      required:
      - rows
      - errors
      - auc
      - t_max
      - thresholds
      - curve
      type: object
    FmapMethod:
      description: Closed-form functional-map method of `POST /fmap`.
      enum:
      - fm
      - least_squares
      type: string
    FmapRequest:
      additionalProperties: false
      description: '`POST /fmap`.'
      properties:
        descriptors:
          $ref: '#/components/schemas/DescriptorSpec'
          description: Descriptors (default WKS with 100 energies).
        k:
          description: |-
            Basis size on both shapes (default 30): at least 2 (the descriptors need an eigenvalue
            above zero), at most the server's `max_k` (default 300) and the smaller mesh's vertex
            count − 1.
          maximum: 1000
          minimum: 2
          type: integer
        method:
          $ref: '#/components/schemas/FmapMethod'
          description: Method (default `fm`).
        mu:
          description: Mask weight μ of `fm` (default 0.1).
          format: double
          minimum: 0
          type: number
        source:
          description: Id of the stored source mesh X.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
        target:
          description: Id of the stored target mesh Y.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      required:
      - source
      - target
      type: object
    FmapResponse:
      description: Answer of `POST /fmap`.
      properties:
        c1:
          $ref: '#/components/schemas/Matrix'
          description: |-
            `C1` (k_Y×k_X) in the unit-area bases: maps source coefficients to target
            coefficients.
        cache:
          $ref: '#/components/schemas/PairCache'
          description: Whether the bases came from the cache.
        descriptors:
          description: Descriptor columns used (after dropping zero columns).
          minimum: 0
          type: integer
        direction:
          description: '`source_to_target` (C1 maps source coefficients to target coefficients).'
          type: string
        k:
          description: Basis size.
          minimum: 0
          type: integer
        seconds:
          description: Wall-clock seconds spent on the request.
          format: double
          type: number
        shape:
          description: '`[rows, cols]` of `C1`.'
          items:
            minimum: 0
            type: integer
          type: array
        source:
          description: Source id.
          type: string
        target:
          description: Target id.
          type: string
      required:
      - source
      - target
      - k
      - c1
      - shape
      - direction
      - descriptors
      - cache
      - seconds
      type: object
    FormatName:
      description: A mesh format name, as the `format` query parameter spells it.
      enum:
      - off
      - ply
      - obj
      type: string
    Health:
      description: Answer of the probes.
      properties:
        backend:
          description: |-
            With the NATS backend (`--nats`): why it cannot serve now; absent when it can (or when
            the server has none).
          type:
          - string
          - 'null'
        body_budget_free_bytes:
          description: Bytes left in the budget of request bodies held at once.
          format: int64
          minimum: 0
          type: integer
        connections:
          description: Open client connections.
          minimum: 0
          type: integer
        queue_depth:
          description: Jobs waiting for a worker.
          minimum: 0
          type: integer
        requests_in_flight:
          description: Requests being handled (their bodies read).
          minimum: 0
          type: integer
        running:
          description: Jobs running.
          minimum: 0
          type: integer
        saturated:
          description: |-
            What is saturated (`compute queue`, `requests in flight`, `body budget`,
            `connections`); empty when ready.
          items:
            type: string
          type: array
        status:
          description: '`ok` (healthz); `ready`, `overloaded`, `backend-unavailable` or `stopping` (readyz).'
          type: string
      required:
      - status
      - queue_depth
      - running
      - requests_in_flight
      - body_budget_free_bytes
      - connections
      - saturated
      type: object
    JobKind:
      description: The kind of a job.
      enum:
      - match
      - spectrum
      type: string
    JobPairs:
      description: Progress of a batch.
      properties:
        done:
          description: Pairs finished with a result.
          minimum: 0
          type: integer
        failed:
          description: Pairs finished with an error.
          minimum: 0
          type: integer
        total:
          description: Pairs in the job.
          minimum: 0
          type: integer
      required:
      - total
      - done
      - failed
      type: object
    JobRequest:
      additionalProperties: false
      description: |-
        `POST /jobs`. A `match` job names `source` and `target` (one pair), `source` and `targets`
        (one template against many meshes: a batch), or `meshes` (every pair `[meshes[i],
        meshes[j]]`, i < j: a batch); `options` are those of `/match`. A `spectrum` job names
        `mesh`, `k` and `eigenvectors` as `/spectrum` does.
      properties:
        eigenvectors:
          description: 'spectrum: also return the eigenvectors (default false).'
          type:
          - boolean
          - 'null'
        k:
          description: 'spectrum: number of eigenpairs (default 100).'
          maximum: 1000
          minimum: 1
          type:
          - integer
          - 'null'
        kind:
          $ref: '#/components/schemas/JobKind'
          description: What to compute.
        mesh:
          description: 'spectrum: id of the mesh.'
          pattern: ^[0-9a-fA-F]{64}$
          type:
          - string
          - 'null'
        meshes:
          items:
            pattern: ^[0-9a-fA-F]{64}$
            type: string
          maxItems: 89
          minItems: 2
          type: array
        options:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/MatchOptionsSpec'
            description: 'match: the options of `/match`.'
        source:
          description: 'match: id of the source mesh.'
          pattern: ^[0-9a-fA-F]{64}$
          type:
          - string
          - 'null'
        target:
          description: 'match: id of the target mesh (one pair).'
          pattern: ^[0-9a-fA-F]{64}$
          type:
          - string
          - 'null'
        targets:
          items:
            pattern: ^[0-9a-fA-F]{64}$
            type: string
          maxItems: 4000
          minItems: 1
          type: array
      required:
      - kind
      type: object
    JobSeconds:
      description: Seconds a job has spent so far.
      properties:
        queued:
          description: From submission to the start of its latest attempt (or to now).
          format: double
          type: number
        running:
          description: Of its latest attempt, to its end (or to now).
          format: double
          type: number
      required:
      - queued
      - running
      type: object
    JobState:
      description: Where a job is in its life.
      enum:
      - queued
      - running
      - done
      - failed
      - cancelled
      type: string
    JobView:
      description: A job, as `GET /jobs/{id}` and `POST /jobs` answer.
      properties:
        attempts:
          description: 'Deliveries to a worker so far (above 1: it was taken over or handed back).'
          format: int32
          minimum: 0
          type: integer
        error:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/Problem'
            description: Why it failed.
        finished_at:
          description: End of the job.
          format: double
          type:
          - number
          - 'null'
        id:
          description: The job id (64 hex digits, derived from what it computes).
          type: string
        kind:
          $ref: '#/components/schemas/JobKind'
          description: What it computes.
        pairs:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/JobPairs'
            description: Progress of a batch.
        replica:
          description: The replica that ran its latest attempt.
          type:
          - string
          - 'null'
        result:
          description: |-
            When done and small enough (the server's `--job-inline-bytes`): the result itself, the
            object `/match` (or `/spectrum`) answers, or for a batch one entry per pair.
          type:
          - object
          - 'null'
        result_url:
          description: 'When done: where the result is (`GET`).'
          type:
          - string
          - 'null'
        seconds:
          $ref: '#/components/schemas/JobSeconds'
          description: Timings.
        stage:
          description: What it is doing (`queued`, `matching`, `pair 3/10`, `done`, ...).
          type: string
        started_at:
          description: Start of the latest attempt.
          format: double
          type:
          - number
          - 'null'
        state:
          $ref: '#/components/schemas/JobState'
          description: Where it is.
        submitted_at:
          description: Submission time, seconds since the Unix epoch.
          format: double
          type: number
      required:
      - id
      - kind
      - state
      - stage
      - attempts
      - submitted_at
      - seconds
      type: object
    MapDirection:
      description: Which map a `POST /pointmap` matrix is.
      enum:
      - source_to_target
      - target_to_source
      type: string
    MapMatrix:
      additionalProperties: false
      description: |-
        The functional map of `POST /pointmap`: a dense matrix, row-major, as `/fmap` and `/cfm`
        return it (`rows × cols` entries; its `direction` text is ignored).
      properties:
        cols:
          description: 'Columns: k_X for `C1`, k_Y for `C2` (same limits).'
          maximum: 1000
          minimum: 1
          type: integer
        data:
          description: '`rows × cols` entries, row after row.'
          items:
            format: double
            type: number
          type: array
        direction:
          description: What the matrix maps (ignored).
          type:
          - string
          - 'null'
        order:
          $ref: '#/components/schemas/MapOrder'
          description: '`row-major` (the default).'
        rows:
          description: |-
            Rows: k_Y for `C1`, k_X for `C2` (at most the server's `max_k` and the mesh's vertex
            count − 1).
          maximum: 1000
          minimum: 1
          type: integer
      required:
      - rows
      - cols
      - data
      type: object
    MapOrder:
      description: 'Order of the entries of a [`MapMatrix`]: row after row.'
      enum:
      - row-major
      type: string
    MatchDescriptors:
      description: Descriptor family of `/match` (the pipeline's `--descriptors`).
      enum:
      - wks
      - hks
      - landmarks
      - shot
      type: string
    MatchDiagnostics:
      description: Pipeline diagnostics of a match (non-finite values are `null`).
      properties:
        coupling_residual:
          description: '`‖C2 C1 − I‖_F` of the final maps.'
          format: double
          type:
          - number
          - 'null'
        coupling_residual_initial:
          description: '`‖C2 C1 − I‖_F` of the initial maps.'
          format: double
          type:
          - number
          - 'null'
        descriptors:
          description: Descriptor columns used.
          minimum: 0
          type: integer
        iterations:
          description: Iterations of the method's solver.
          minimum: 0
          type: integer
        objective:
          description: Final objective (null for closed-form methods).
          format: double
          type:
          - number
          - 'null'
        orientation:
          description: |-
            Orientation score of `target_to_source` in [−1, 1]: +1 when every image triangle keeps
            its orientation, −1 for a mirror (left/right flipped) map (no ground truth needed; null
            when every image triangle is degenerate).
          format: double
          type:
          - number
          - 'null'
        orientation_retry:
          description: |-
            The candidates of the orientation retry, the first run first (empty when its score
            was not below `retry_below`).
          items:
            $ref: '#/components/schemas/MatchRetryCandidate'
          type: array
        proxy:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/MatchProxy'
            description: |-
              Present when the pair was matched through coarse proxies (meshes above the
              `proxy_above` threshold): the vertex counts the pipeline ran on. The point maps are
              lifted to every vertex; `c1`, `c2` and the other diagnostics are the proxies'.
        schedules:
          description: |-
            The two sample schedules' scores, `all` first, when they were compared (the `both`
            schedule, when the first run is kept; absent otherwise).
          items:
            $ref: '#/components/schemas/MatchScheduleScores'
          type: array
        spectral_energy:
          description: |-
            ZoomOut energy of the final maps, `Σ_y m_y ‖Ψ[y] − (Φ C1ᵀ)[π_YX(y)]‖²` on unit-area
            shapes (no ground truth needed; lower is more consistent).
          format: double
          type:
          - number
          - 'null'
      required:
      - iterations
      - descriptors
      - orientation_retry
      type: object
    MatchJsonRequest:
      additionalProperties: false
      description: '`POST /match` with stored meshes.'
      properties:
        options:
          $ref: '#/components/schemas/MatchOptionsSpec'
          description: Options.
        source:
          description: Id of the stored source mesh X.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
        target:
          description: Id of the stored target mesh Y.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      required:
      - source
      - target
      type: object
    MatchMethod:
      description: Initial-map method of `/match`.
      enum:
      - cfm
      - fm
      - fmn
      type: string
    MatchMultipart:
      additionalProperties: false
      description: |-
        `POST /match` with uploads: parts `source` and `target` (mesh files, OFF, PLY or OBJ; the
        format from the part's Content-Type, its file name, or sniffed) and an optional part
        `options`, a JSON object. Each part at most once; no other parts.
      properties:
        options:
          $ref: '#/components/schemas/MatchOptionsSpec'
          description: Options, a JSON object (as `options` of the JSON form; not `null`).
        source:
          contentMediaType: application/octet-stream
          description: Source mesh file.
          format: binary
          type: string
        target:
          contentMediaType: application/octet-stream
          description: Target mesh file.
          format: binary
          type: string
      required:
      - source
      - target
      type: object
    MatchOptionsSpec:
      additionalProperties: false
      description: Options of `/match`, with the defaults of `cfm match`.
      properties:
        descriptors:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/MatchDescriptors'
            description: Descriptor family (default `wks`, as `cfm match`).
        k:
          description: |-
            Final basis size (default 100); at least `k_init`, and at most the server's `max_k`
            (default 300) and the smaller mesh's vertex count − 1.
          maximum: 1000
          minimum: 2
          type:
          - integer
          - 'null'
        k_init:
          description: Basis size of the initial maps (default 20); at most `k`.
          maximum: 1000
          minimum: 2
          type:
          - integer
          - 'null'
        landmarks:
          description: Landmark pairs `[source_vertex, target_vertex]` (0-based)
          items:
            description: '`[source_vertex, target_vertex]`'
            items:
              description: A 0-based vertex index
              maximum: 4294967294
              minimum: 0
              type: integer
            maxItems: 2
            minItems: 2
            type: array
          type: array
        method:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/MatchMethod'
            description: Initial-map method (default `fm`, as `cfm match`).
        refine:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/MatchRefine'
            description: Refinement (default `zoomout`).
        retry_below:
          description: |-
            Orientation retry threshold (default 0.5, as `cfm match --retry-below`): when the
            final map's orientation score is below it, the default pipeline also runs from
            descriptors on half the eigenpairs and, for a negative score, from the map composed
            with the source's reflective self-map, and keeps the best-oriented map. −1 turns it off.
          format: double
          type:
          - number
          - 'null'
      type: object
    MatchProxy:
      description: The meshes a proxied match ran on.
      properties:
        source_vertices:
          description: Vertices of the source the pipeline ran on (its proxy, or the source itself).
          minimum: 0
          type: integer
        target_vertices:
          description: Vertices of the target the pipeline ran on.
          minimum: 0
          type: integer
      required:
      - source_vertices
      - target_vertices
      type: object
    MatchRefine:
      description: Refinement of `/match`.
      enum:
      - none
      - zoomout
      - icp
      type: string
    MatchResponse:
      description: The object printed by `cfm match` and returned by `POST /match`.
      properties:
        c1:
          $ref: '#/components/schemas/Matrix'
          description: Final `C1` (k×k, source → target coefficients).
        c2:
          $ref: '#/components/schemas/Matrix'
          description: Final `C2` (k×k, target → source coefficients).
        diagnostics:
          $ref: '#/components/schemas/MatchDiagnostics'
          description: Diagnostics.
        k:
          description: Final basis size.
          minimum: 0
          type: integer
        k_init:
          description: Initial basis size.
          minimum: 0
          type: integer
        method:
          description: 'Initial-map method: `fm`, `fm-reg`, `cfm` or `fmn`.'
          type: string
        n_source:
          description: Source vertices.
          minimum: 0
          type: integer
        n_target:
          description: Target vertices.
          minimum: 0
          type: integer
        refine:
          description: 'Refinement: `none`, `zoomout` or `icp`.'
          type: string
        seconds:
          additionalProperties:
            format: double
            type: number
          description: |-
            Seconds per stage: the caller's (`read`, `eigenbases`, `total`) and the pipeline's
            (`descriptors`, `initial_maps`, `refine_and_pointmaps`, `orientation_retry`, …; on the
            default path `refine_and_pointmaps` is also split into `sampling`, `zoomout_samples`,
            `probe_search` and `full_resolution`; with proxies `proxy` and `lift`).
          propertyNames:
            type: string
          type: object
        source:
          description: 'The source: a path, an upload''s file name (else `source`) or a mesh id.'
          type: string
        source_to_target:
          description: For each source vertex, a target vertex.
          items:
            format: int32
            minimum: 0
            type: integer
          type: array
        target:
          description: The target, likewise.
          type: string
        target_to_source:
          description: For each target vertex, a source vertex.
          items:
            format: int32
            minimum: 0
            type: integer
          type: array
      required:
      - source
      - target
      - n_source
      - n_target
      - method
      - refine
      - k
      - k_init
      - target_to_source
      - source_to_target
      - c1
      - c2
      - diagnostics
      - seconds
      type: object
    MatchRetryCandidate:
      description: One candidate of the orientation retry.
      properties:
        descr_k:
          description: Eigenpairs its descriptors were computed from.
          minimum: 0
          type: integer
        orientation:
          description: |-
            Orientation score of its map at the retry's decision size, its sample map carried to
            every target vertex (highest is kept; null when degenerate).
          format: double
          type:
          - number
          - 'null'
        schedule:
          $ref: '#/components/schemas/MatchSampleSchedule'
          description: The samples its ZoomOut used.
        selected:
          description: Whether it is the returned map.
          type: boolean
        spectral_energy:
          description: Spectral energy of that map under its functional map of that size (reported only).
          format: double
          type:
          - number
          - 'null'
        start:
          $ref: '#/components/schemas/MatchRetryStart'
          description: Where it started.
      required:
      - start
      - descr_k
      - schedule
      - selected
      type: object
    MatchRetryStart:
      description: Where a candidate of the orientation retry started from.
      enum:
      - descriptors
      - half-band
      - mirrored
      type: string
    MatchSampleSchedule:
      description: The samples a retry candidate's ZoomOut used.
      enum:
      - all
      - growing
      type: string
    MatchScheduleScores:
      description: |-
        The scores of one sample schedule's map on the samples where the `both` schedule compares
        the two, three quarters of the way from k_init to k (none needs ground truth; null when
        not finite).
      properties:
        coupling_residual:
          description: '`‖C2 C1 − I‖_F` with C2 fitted on the samples (lower is better).'
          format: double
          type:
          - number
          - 'null'
        coverage:
          description: Share of the source samples its sample map hits (higher is better).
          format: double
          type:
          - number
          - 'null'
        orientation:
          description: Orientation score of its sample map carried to every target vertex (higher is better).
          format: double
          type:
          - number
          - 'null'
        round_trip:
          description: |-
            Share of the target samples whose round trip through the samples returns to them
            (higher is better).
          format: double
          type:
          - number
          - 'null'
        schedule:
          $ref: '#/components/schemas/MatchSampleSchedule'
          description: The schedule.
        selected:
          description: Whether it is the returned map (`growing` only when it is better on all four).
          type: boolean
      required:
      - schedule
      - selected
      type: object
    Matrix:
      additionalProperties: false
      description: |-
        A dense matrix, row-major. As input (the service's `/pointmap`), `order` may be omitted
        (only `row-major` is accepted) and `direction` is ignored.
      properties:
        cols:
          description: Columns.
          minimum: 0
          type: integer
        data:
          description: '`rows × cols` entries, row after row.'
          items:
            format: double
            type: number
          type: array
        direction:
          description: What the matrix maps (output only).
          type:
          - string
          - 'null'
        order:
          description: Always `row-major`.
          type: string
        rows:
          description: Rows.
          minimum: 0
          type: integer
      required:
      - rows
      - cols
      - data
      type: object
    MeshGeometry:
      description: A stored mesh's geometry, as the viewer draws it.
      properties:
        faces:
          description: |-
            `3·m` vertex indices (0-based), triangle after triangle; polygons were fan-triangulated
            on import.
          items:
            format: int32
            minimum: 0
            type: integer
          type: array
        id:
          description: The mesh id.
          type: string
        vertices:
          description: '`3·n` coordinates, vertex after vertex, as stored (in the upload''s units).'
          items:
            format: double
            type: number
          type: array
      required:
      - id
      - vertices
      - faces
      type: object
    MeshInfo:
      description: What `POST /meshes` and `GET /meshes/{id}` report about a stored mesh.
      properties:
        area:
          description: Total surface area, in the mesh's units squared.
          format: double
          type: number
        boundary_edges:
          description: Boundary edges (edges with one incident face).
          minimum: 0
          type: integer
        components:
          description: Connected components.
          minimum: 0
          type: integer
        format:
          description: Format the mesh was read from (`off`, `ply` or `obj`).
          type: string
        id:
          description: 'Content hash (64 hex digits): the mesh''s id.'
          type: string
        n_faces:
          description: Triangle count (after fan triangulation of polygons).
          minimum: 0
          type: integer
        n_vertices:
          description: Vertex count.
          minimum: 0
          type: integer
        nonmanifold_edges:
          description: Edges with more than two incident faces.
          minimum: 0
          type: integer
      required:
      - id
      - n_vertices
      - n_faces
      - area
      - components
      - boundary_edges
      - nonmanifold_edges
      - format
      type: object
    PairCache:
      description: Cache status of the two bases of a request.
      properties:
        source:
          $ref: '#/components/schemas/CacheStatus'
          description: Source basis.
        target:
          $ref: '#/components/schemas/CacheStatus'
          description: Target basis.
      required:
      - source
      - target
      type: object
    PointmapRequest:
      additionalProperties: false
      description: '`POST /pointmap`.'
      properties:
        adjoint:
          description: Use the adjoint relation (`Ψ C1` against `Φ`) instead of the standard one.
          type: boolean
        direction:
          $ref: '#/components/schemas/MapDirection'
          description: Which map `map` is.
        map:
          $ref: '#/components/schemas/MapMatrix'
          description: The functional map, in the unit-area bases (as returned by `/fmap` and `/cfm`).
        source:
          description: Id of the stored source mesh X.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
        target:
          description: Id of the stored target mesh Y.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      required:
      - source
      - target
      - map
      - direction
      type: object
    PointmapResponse:
      description: 'Answer of `POST /pointmap`: one of the two maps, as asked.'
      properties:
        cache:
          $ref: '#/components/schemas/PairCache'
          description: Whether the bases came from the cache.
        seconds:
          description: Wall-clock seconds spent on the request.
          format: double
          type: number
        source:
          description: Source id.
          type: string
        source_to_target:
          description: For each source vertex, its target vertex (from `C2`).
          items:
            format: int32
            minimum: 0
            type: integer
          type:
          - array
          - 'null'
        target:
          description: Target id.
          type: string
        target_to_source:
          description: For each target vertex, its source vertex (from `C1`).
          items:
            format: int32
            minimum: 0
            type: integer
          type:
          - array
          - 'null'
      required:
      - source
      - target
      - cache
      - seconds
      type: object
    Problem:
      description: |-
        A problem details object (RFC 9457). `type` is a URN naming the problem class; `field`
        (an extension member) names the offending request field, multipart part or parameter
        when there is one.
      properties:
        detail:
          description: What went wrong with this request.
          type: string
        field:
          description: The offending field, part or parameter, when known.
          type:
          - string
          - 'null'
        retry_after:
          description: Seconds to wait before retrying (429 and 503; also sent as `Retry-After`).
          format: int64
          minimum: 0
          type:
          - integer
          - 'null'
        status:
          description: HTTP status code.
          format: int32
          minimum: 0
          type: integer
        title:
          description: Short human-readable summary of the class.
          type: string
        type:
          description: Problem class, e.g. `urn:cfm:problem:invalid-mesh`.
          type: string
      required:
      - type
      - title
      - status
      - detail
      type: object
    SpectrumRequest:
      additionalProperties: false
      description: '`POST /spectrum`.'
      properties:
        eigenvectors:
          description: Also return the eigenvectors (|V|×k), default false.
          type: boolean
        k:
          description: |-
            Number of eigenpairs (including the null space), default 100; at most the server's
            `max_k` (default 300) and the mesh's vertex count − 1.
          maximum: 1000
          minimum: 1
          type: integer
        mesh:
          description: Id of a stored mesh.
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      required:
      - mesh
      type: object
    SpectrumResponse:
      description: Answer of `POST /spectrum`.
      properties:
        cache:
          $ref: '#/components/schemas/CacheStatus'
          description: Whether the basis came from the cache.
        eigenvalues:
          description: Eigenvalues of `S φ = λ D φ`, ascending, in the mesh's units.
          items:
            format: double
            type: number
          type: array
        eigenvectors:
          oneOf:
          - type: 'null'
          - $ref: '#/components/schemas/Matrix'
            description: The D-orthonormal eigenvectors, |V|×k (when asked for).
        k:
          description: Number of eigenpairs returned.
          minimum: 0
          type: integer
        mesh:
          description: The mesh id.
          type: string
        n_components:
          description: Connected components (zero eigenvalues).
          minimum: 0
          type: integer
        seconds:
          description: Wall-clock seconds spent on the request.
          format: double
          type: number
      required:
      - mesh
      - k
      - eigenvalues
      - n_components
      - cache
      - seconds
      type: object
  securitySchemes:
    bearer:
      description: 'An API key, `Authorization: Bearer <key>`. Needed only when the server has a key file; without one it runs open and ignores the header.'
      scheme: bearer
      type: http
info:
  description: Dense shape correspondence with (coupled) functional maps. Every error is an RFC 9457 problem (application/problem+json). A request that runs past the server's deadline is cancelled and answered 504 (the one status of cancellation). Functional maps are in the unit-area eigenbases (the basis of a mesh scaled to area 1), so answers do not depend on the meshes' units; C1 is k_Y×k_X and maps source coefficients to target coefficients.
  license:
    identifier: MIT OR Apache-2.0
    name: MIT OR Apache-2.0
  title: cfm service
  version: 0.1.0
openapi: 3.1.0
paths:
  /cfm:
    post:
      operationId: cfm
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/CfmRequest'
        required: true
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CfmResponse'
          description: C1, C2 and diagnostics
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown mesh id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not JSON
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Invalid parameter (names it): a value the schema does not allow, a key given twice, or one that does not fit the meshes or the configuration (k at most the server''s max_k and the vertex count − 1, landmark vertices that exist)'
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: Coupled functional maps `C1`, `C2` (paper eq. 10).
      tags:
      - compute
  /evaluate:
    post:
      operationId: evaluate
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/EvaluateRequest'
        required: true
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Evaluation'
          description: One error per scored truth row (`rows` names their target vertices), the mean, the curve and its area
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown mesh id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not JSON
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Invalid parameter (names it): a value the schema does not allow, a key given twice, or one that does not fit the meshes or the configuration (k at most the server''s max_k and the vertex count − 1, landmark vertices that exist)'
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: |-
        Geodesic errors of a target→source point map against a ground truth, with the Princeton
        curve and its area.
      tags:
      - compute
  /fmap:
    post:
      operationId: fmap
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/FmapRequest'
        required: true
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/FmapResponse'
          description: C1 with its shape and direction
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown mesh id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not JSON
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Invalid parameter (names it): a value the schema does not allow, a key given twice, or one that does not fit the meshes or the configuration (k at most the server''s max_k and the vertex count − 1, landmark vertices that exist)'
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: A functional map `C1` (source → target coefficients) by a closed-form method.
      tags:
      - compute
  /healthz:
    get:
      operationId: healthz
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
          description: Alive
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
      summary: 'Liveness: the process answers.'
      tags:
      - probes
  /jobs:
    post:
      operationId: submit
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobRequest'
        required: true
      responses:
        '202':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
          description: Accepted (queued, or the same job already known); poll `Location`
          headers:
            location:
              description: /jobs/{id}
              schema:
                type: string
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: A mesh id that is not stored (names the field)
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not JSON
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Invalid parameter (names it)
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '501':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The server runs without the shared backend (`--nats`)
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: |-
        Submits a job. The id is derived from what the job computes: the same request again names
        the same job (202 with its current state; a job that failed or was cancelled is queued
        again, one that is done keeps its result).
      tags:
      - jobs
  /jobs/{id}:
    delete:
      operationId: cancel
      parameters:
      - description: Job id (64 hex digits)
        in: path
        name: id
        required: true
        schema:
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
          description: Cancelled (or cancelled before)
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown job
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '409':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The job has ended (done or failed)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '501':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The server runs without the shared backend (`--nats`)
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: Cancels a queued or running job (a running one stops at its next cancellation check).
      tags:
      - jobs
    get:
      operationId: status
      parameters:
      - description: Job id (64 hex digits)
        in: path
        name: id
        required: true
        schema:
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
          description: The job
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown job
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '501':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The server runs without the shared backend (`--nats`)
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: A job's state, timings and, when done, its result (inline when small, else `result_url`).
      tags:
      - jobs
  /match:
    post:
      operationId: match_shapes
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/MatchJsonRequest'
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/MatchMultipart'
        description: Either multipart with parts `source`, `target` (mesh files) and optional `options` (JSON), or JSON naming two stored meshes.
        required: true
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MatchResponse'
          description: The match, as `cfm match` prints it. Header `x-cfm-basis-cache` says where the bases came from.
          headers:
            x-cfm-basis-cache:
              description: e.g. `source=hit, target=miss`
              schema:
                type: string
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON or multipart
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown mesh id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Neither JSON nor multipart, or an unknown mesh format
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Invalid mesh or parameter (names it)
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: 'Dense correspondence between two meshes: the object `cfm match` prints.'
      tags:
      - compute
  /meshes:
    post:
      operationId: upload_mesh
      parameters:
      - description: |-
          Mesh format (`off`, `ply`, `obj`, lowercase); overrides the Content-Type. Omitted with
          a generic Content-Type (or none), the format is sniffed from the content.
        in: query
        name: format
        required: false
        schema:
          $ref: '#/components/schemas/FormatName'
      requestBody:
        content:
          application/octet-stream:
            schema:
              format: binary
              type: string
          model/obj:
            schema:
              format: binary
              type: string
          model/off:
            schema:
              format: binary
              type: string
          model/ply:
            schema:
              format: binary
              type: string
          text/plain:
            schema:
              format: binary
              type: string
        description: A mesh file (OFF, PLY or OBJ). The format comes from the `format` query parameter, the Content-Type (model/obj, model/ply, model/off, ...), or is sniffed.
        required: true
      responses:
        '201':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MeshInfo'
          description: Stored (the same geometry always gets the same id, whatever the format). `format` is the format of this upload; `GET /meshes/{id}` reports the format of the upload that first stored the geometry.
          headers:
            location:
              description: /meshes/{id}
              schema:
                type: string
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed query
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown format
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Invalid mesh (names the face, vertex or line)
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
        '507':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: No room to keep the mesh (the cache directory's cap is taken by stored meshes, or its disk is full)
      security:
      - bearer: []
      - {}
      summary: Uploads a mesh file; stores it under its content hash.
      tags:
      - meshes
  /meshes/{id}:
    delete:
      operationId: delete_mesh
      parameters:
      - description: Mesh id (64 hex digits)
        in: path
        name: id
        required: true
        schema:
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      responses:
        '204':
          description: Removed
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown or evicted id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: |-
        Removes a stored mesh, from memory and from the cache directory (its cached bases stay until
        evicted).
      tags:
      - meshes
    get:
      operationId: get_mesh
      parameters:
      - description: Mesh id (64 hex digits)
        in: path
        name: id
        required: true
        schema:
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MeshInfo'
          description: The mesh; `format` is that of the upload that first stored it
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown or evicted id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: A stored mesh's summary.
      tags:
      - meshes
  /meshes/{id}/geometry:
    get:
      operationId: get_geometry
      parameters:
      - description: Mesh id (64 hex digits)
        in: path
        name: id
        required: true
        schema:
          type: string
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/MeshGeometry'
          description: The vertices and triangles, flattened
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown or evicted id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: A stored mesh's vertices and triangles, in the order every map's indices refer to.
      tags:
      - meshes
  /metrics:
    get:
      operationId: metrics
      responses:
        '200':
          content:
            text/plain:
              schema:
                type: string
          description: Requests and latencies by route and status, queue depth, running jobs, cache hits/misses/bytes
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: Prometheus metrics (text format 0.0.4).
      tags:
      - probes
  /openapi.json:
    get:
      operationId: openapi_json
      responses:
        '200':
          content:
            application/json:
              schema:
                type: object
          description: The OpenAPI 3.1 document
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: This OpenAPI document, as JSON.
      tags:
      - probes
  /openapi.yaml:
    get:
      operationId: openapi_yaml
      responses:
        '200':
          content:
            application/yaml:
              schema:
                type: object
          description: The OpenAPI 3.1 document
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: This OpenAPI document, as YAML (the committed openapi/openapi.yaml).
      tags:
      - probes
  /pointmap:
    post:
      operationId: pointmap
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/PointmapRequest'
        required: true
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PointmapResponse'
          description: '`target_to_source` (from C1) or `source_to_target` (from C2)'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown mesh id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not JSON
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Invalid parameter (names it, e.g. map.data): besides what the schema states, `rows × cols` must be the number of entries, and rows and cols at most the configured `max_k` and the mesh''s vertex count − 1'
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: The point map of a functional map.
      tags:
      - compute
  /readyz:
    get:
      operationId: readyz
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
          description: Ready
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '503':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
          description: Saturated, the shared backend unreachable, or stopping
      summary: |-
        Readiness: 200 while a request would be taken; 503 while the compute queue, the requests
        in flight, the body budget or the connections are saturated (`overloaded`, naming them),
        the NATS backend cannot serve (`backend-unavailable`, with the reason in `backend`), or the
        server is stopping (`stopping`).
      tags:
      - probes
  /results/{id}:
    get:
      operationId: result
      parameters:
      - description: Job id (64 hex digits)
        in: path
        name: id
        required: true
        schema:
          pattern: ^[0-9a-fA-F]{64}$
          type: string
      responses:
        '200':
          content:
            application/json:
              schema:
                type: object
          description: 'The result: the object `/match` or `/spectrum` answers, or for a batch one entry per pair'
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: No result under this id (yet)
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '501':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The server runs without the shared backend (`--nats`)
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded (the compute queue, the request slots, the body budget or the connections are full), stopping, or the shared backend (NATS) unreachable (`backend-unavailable`); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
      security:
      - bearer: []
      - {}
      summary: 'A result by id: of a job, or of one pair of a batch (the pair''s own job id).'
      tags:
      - jobs
  /spectrum:
    post:
      operationId: spectrum
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/SpectrumRequest'
        required: true
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SpectrumResponse'
          description: The eigenpairs; `cache` says whether the basis came from the cache
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Malformed JSON
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'No API key, or one the server does not know (only when the server has a key file); sent with `WWW-Authenticate: Bearer`'
        '403':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The key's role does not allow this request, the mesh belongs to another key, or the request comes from a foreign web origin
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Unknown mesh id
        '405':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Method not allowed on this path (the `Allow` header lists the methods)
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The body did not arrive within the server's body timeout; the connection is closed
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Body larger than the limit
        '414':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: The request target (path and query) is longer than 8 KiB
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Not JSON
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Invalid parameter (names it): a value the schema does not allow, a key given twice, or one that does not fit the meshes or the configuration (k at most the server''s max_k and the vertex count − 1, landmark vertices that exist)'
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: This client is over one of its own limits (connections from its address, meshes stored under its key); retry after `Retry-After` seconds
          headers:
            retry-after:
              description: Seconds to wait before retrying
              schema:
                minimum: 0
                type: integer
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: Overloaded
        '504':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          description: 'Deadline exceeded: the request was cancelled'
      security:
      - bearer: []
      - {}
      summary: Eigenvalues (and optionally eigenvectors) of a stored mesh's Laplacian.
      tags:
      - compute
