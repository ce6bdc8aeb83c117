openapi: 3.1.0
info:
  title: spinrate
  version: 0.1.0
  summary: Measures how fast an object spins (RPM) from a short phone video.
  description: |
    Upload a clip, poll the job, read the result. Every error body is
    `{"error": {"code", "message", "field"?}}` with a stable machine-readable `code`.
    Jobs are durable: a `202 Accepted` job survives restarts and runs exactly to one final state.

    **Authentication.** Every `/v1` request carries an API key, `Authorization: Bearer TOKEN`
    (an administrator creates keys with `spinrate keys create --name NAME [--admin]`; the token
    is printed once). A key sees, lists, cancels and replays (`Idempotency-Key`) only its own
    jobs: another key's job answers 404 like an unknown id. An admin key sees every job and
    reaches `/metrics`. A server on a loopback address may run with `--no-auth`, where no key is
    needed. The dashboard, `/openapi.yaml`, `/healthz` and `/readyz` are always open. A
    state-changing request whose `Origin` is another site is refused (403
    `cross_origin_refused`).

    **Limits.** Per key: uploads per minute and jobs queued or running at once (429 +
    Retry-After). Per server: uploads received at once (`--max-concurrent-uploads`, 503
    `too_many_uploads`) and the queue (503 `queue_full`), both taken before the body is read
    (a client sending `Expect: 100-continue` is answered without sending it; the queue is the
    one shared by every API process of a scaled-out service, and is checked again when the job
    is stored, so a full queue can also refuse an upload after its body); a header-read
    deadline that also closes idle connections (`--header-timeout-secs`), a body idle timeout
    (`--body-idle-timeout-secs`, 408 `body_timeout`), whole-request deadlines
    (`--upload-timeout-secs`, `--request-timeout-secs`, 408 `request_timeout`) and a cap on
    open connections (`--max-connections`; more wait in the listen backlog). Clip limits:
    `--max-upload-bytes`, `--max-clip-seconds`, `--max-frames`, `--max-pixels` and the
    per-job memory budget `--max-job-memory` (422 `clip_too_demanding`).
  license:
    name: MIT
servers:
  - url: http://127.0.0.1:8080
security:
  - apiKey: []

paths:
  /v1/jobs:
    post:
      operationId: createJob
      summary: Upload a clip and queue its measurement
      description: |
        The `video` part is streamed to disk and probed before the job is queued; bad clips are
        refused with a 4xx and nothing is stored. A retried request with the same
        `Idempotency-Key` (and the same clip and metadata) returns the job the first attempt
        created instead of a new one.
      parameters:
        - name: Idempotency-Key
          in: header
          required: false
          description: 1–255 visible ASCII characters chosen by the client per logical upload.
          schema: {type: string, minLength: 1, maxLength: 255}
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required: [video]
              properties:
                video:
                  type: string
                  format: binary
                  description: The clip (any container and codec FFmpeg decodes).
                metadata:
                  $ref: '#/components/schemas/Metadata'
            encoding:
              metadata:
                contentType: application/json
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '202':
          description: Accepted and queued (or, with `Idempotent-Replayed`, accepted earlier).
          headers:
            Location:
              description: The job's URL, `/v1/jobs/{id}`.
              schema: {type: string}
            ETag:
              schema: {type: string}
            Idempotent-Replayed:
              description: '`true` when this answers a retry of an earlier upload.'
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '400':
          description: |
            Malformed form (`invalid_multipart`), no `video` part (`missing_video`), unknown or
            repeated parts (`unexpected_part`, `duplicate_part`), bad `Idempotency-Key`
            (`invalid_idempotency_key`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '413':
          description: The video (`upload_too_large`) or the metadata (`metadata_too_large`) is over its limit.
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '415':
          description: Not a video (`not_a_video`, `no_video_stream`, `unsupported_codec`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '422':
          description: |
            The clip cannot be measured (`empty_file`, `corrupt_video`, `clip_too_long`,
            `too_many_frames`, `too_many_pixels`), its measurement's memory estimate (from the
            picture size) is over the service's per-job budget, `--max-job-memory`
            (`clip_too_demanding`: film at a lower resolution or crop), the metadata is not JSON
            (`metadata_not_json`) or a field is out of range (`invalid_metadata`, with `field`),
            or the `Idempotency-Key` was used for a different upload (`idempotency_key_reused`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '408':
          description: |
            The body stalled for longer than `--body-idle-timeout-secs` (`body_timeout`) or the
            upload took longer than `--upload-timeout-secs` (`request_timeout`); nothing is kept.
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '429':
          description: |
            This key's uploads in the last minute (`upload_rate_exceeded`) or its jobs queued or
            running (`too_many_jobs_in_flight`) are at its limit.
          headers:
            Retry-After:
              description: Seconds after which a retry is likely to be accepted.
              schema: {type: integer, minimum: 1}
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '503':
          description: |
            The queue is full (`queue_full`), every upload slot is taken (`too_many_uploads`) or
            the service is stopping (`shutting_down`). Refused before the body is read.
          headers:
            Retry-After:
              description: Seconds after which a retry is likely to be accepted.
              schema: {type: integer, minimum: 1}
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
    get:
      operationId: listJobs
      summary: List jobs, newest first
      parameters:
        - name: limit
          in: query
          schema: {type: integer, minimum: 1, maximum: 100, default: 20}
        - name: cursor
          in: query
          description: The `next_cursor` of the previous page.
          schema: {type: string}
        - name: status
          in: query
          description: Only jobs in these states (comma-separated).
          schema: {type: string, example: 'queued,running'}
        - name: If-None-Match
          in: header
          description: |
            The ETag of an earlier answer for the same query: while no job on the page changed
            (and none was added before it), the answer is an empty 304, so polling costs little.
          schema: {type: string}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: One page of jobs.
          headers:
            ETag:
              description: Changes whenever a job on the page changes or the page's jobs change.
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/JobList'}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.
        '400':
          description: A bad query parameter (`invalid_query`, with `field`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  /v1/jobs/{id}:
    get:
      operationId: getJob
      summary: A job's state and, once it has succeeded, its result
      parameters:
        - $ref: '#/components/parameters/JobId'
        - name: If-None-Match
          in: header
          description: An ETag from an earlier answer; unchanged jobs answer 304.
          schema: {type: string}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The job.
          headers:
            ETag:
              schema: {type: string}
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.
        '404':
          description: No such job (`job_not_found`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  /v1/jobs/{id}/cancel:
    post:
      operationId: cancelJob
      summary: Cancel a queued or running job
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The job was queued and is now canceled.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '202':
          description: The job is running; its worker stops it and it ends `canceled`.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/Job'}
        '404':
          description: No such job (`job_not_found`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '409':
          description: The job has already finished (`job_already_finished`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  /v1/jobs/{id}/diagnostics:
    get:
      operationId: getJobDiagnostics
      summary: The engine's diagnostics for a succeeded job
      parameters:
        - $ref: '#/components/parameters/JobId'
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: Stage figures, ellipse and centre, per-method estimates and timings.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/DiagnosticsDocument'}
        '404':
          description: No such job (`job_not_found`), or it ended without a measurement (`no_diagnostics`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '409':
          description: The job is still queued or running (`job_not_finished`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  /v1/jobs/{id}/overlay.png:
    get:
      operationId: getJobOverlay
      summary: The first analysed frame with what the measurement saw drawn on it
      description: |
        The frame the track positions refer to (the first of the measurement window), upright as
        displayed, at up to 1024 px on its longer side (smaller frames are enlarged by a whole
        factor to at least 640 px), above a legend strip: kept tracked points (green dots) and
        rejected ones (orange crosses), the fitted ellipses of a sample of kept points, the
        object's common ellipse (blue), the polar ring of the image-correlation estimate (inner and
        outer, dashed pink) and the rotation centre (yellow).
        Drawn by the worker when the job succeeds, before the job is shown as finished, and
        never changed afterwards (cacheable for good).
      parameters:
        - $ref: '#/components/parameters/JobId'
        - name: If-None-Match
          in: header
          description: The picture's ETag from an earlier answer; answers 304.
          schema: {type: string}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The PNG.
          headers:
            ETag:
              schema: {type: string}
            Cache-Control:
              schema: {type: string, example: 'private, max-age=31536000, immutable'}
          content:
            image/png:
              schema: {type: string, format: binary}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.
        '404':
          description: |
            No such job (`job_not_found`); the job failed or was canceled, so there was nothing to
            draw (`no_diagnostics`); or the picture could not be drawn (`picture_unavailable`,
            the reason is in the server log).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '409':
          description: The job is still queued or running (`job_not_finished`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  /v1/jobs/{id}/plot.png:
    get:
      operationId: getJobPlot
      summary: Angle and speed against time, with each method's estimate
      description: |
        1000×1000 px, three panels sharing the time axis (seconds): the cumulative rotation angle
        (°) per frame with the fitted line; the angle's residual from that line (°); and the speed
        (RPM) over time with its uncertainty band, each method's figure as a dashed line and the
        reported figure as a solid one. The measurement window, when one was asked for, is shaded.
        Drawn by the worker when the job succeeds, before the job is shown as finished, and
        never changed afterwards (cacheable for good).
      parameters:
        - $ref: '#/components/parameters/JobId'
        - name: If-None-Match
          in: header
          description: The picture's ETag from an earlier answer; answers 304.
          schema: {type: string}
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The PNG.
          headers:
            ETag:
              schema: {type: string}
            Cache-Control:
              schema: {type: string, example: 'private, max-age=31536000, immutable'}
          content:
            image/png:
              schema: {type: string, format: binary}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.
        '404':
          description: |
            No such job (`job_not_found`); the job failed or was canceled, so there was nothing to
            draw (`no_diagnostics`); or the picture could not be drawn (`picture_unavailable`,
            the reason is in the server log).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '409':
          description: The job is still queued or running (`job_not_finished`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  /:
    get:
      security: []
      operationId: dashboard
      summary: The dashboard (one HTML page)
      description: |
        Lists the jobs (polling `GET /v1/jobs` with `If-None-Match`), shows a job with its result,
        pictures, camera metadata and candidates, uploads clips with their metadata and cancels
        jobs. Its script and style sheet are compiled into the binary; it needs nothing else.
      responses:
        '200':
          description: The page.
          content:
            text/html:
              schema: {type: string}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.

  /dashboard/app.js:
    get:
      security: []
      operationId: dashboardScript
      summary: The dashboard's script
      responses:
        '200':
          description: The script.
          content:
            text/javascript:
              schema: {type: string}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.

  /dashboard/app.css:
    get:
      security: []
      operationId: dashboardStyle
      summary: The dashboard's style sheet
      responses:
        '200':
          description: The style sheet.
          content:
            text/css:
              schema: {type: string}
        '304':
          description: Unchanged since the ETag in `If-None-Match`.

  /dashboard/api-key.js:
    get:
      operationId: dashboardApiKeyScript
      security: []
      summary: 'The browser-side API key helpers the dashboard and the capture page share.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            text/javascript:
              schema: {type: string}
        '304':
          description: Unchanged.
  /capture:
    get:
      operationId: capturePage
      security: []
      summary: 'The phone capture page (HTML): film, upload and read the answer from a phone''s browser.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            text/html:
              schema: {type: string}
        '304':
          description: Unchanged.
  /capture/capture.js:
    get:
      operationId: captureJs
      security: []
      summary: 'The capture page''s script.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            text/javascript:
              schema: {type: string}
        '304':
          description: Unchanged.
  /capture/capture.css:
    get:
      operationId: captureCss
      security: []
      summary: 'The capture page''s style sheet.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            text/css:
              schema: {type: string}
        '304':
          description: Unchanged.
  /capture/manifest.webmanifest:
    get:
      operationId: captureManifestWebmanifest
      security: []
      summary: 'The web app manifest, so the capture page installs to the home screen.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            application/manifest+json:
              schema: {type: string}
        '304':
          description: Unchanged.
  /capture/icon-192.png:
    get:
      operationId: captureIcon192Png
      security: []
      summary: 'The app icon, 192×192.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            image/png:
              schema: {type: string}
        '304':
          description: Unchanged.
  /capture/icon-512.png:
    get:
      operationId: captureIcon512Png
      security: []
      summary: 'The app icon, 512×512.'
      responses:
        '200':
          description: The file (with an ETag; `If-None-Match` gets 304).
          content:
            image/png:
              schema: {type: string}
        '304':
          description: Unchanged.
  /openapi.yaml:
    get:
      security: []
      operationId: openapi
      summary: This description of the API
      responses:
        '200':
          description: The OpenAPI document (ETag; 304 to a matching If-None-Match).
          content:
            application/yaml:
              schema: {type: string}
        '304':
          description: Not modified.

  /healthz:
    get:
      security: []
      operationId: healthz
      summary: The process is alive
      responses:
        '200':
          description: Alive.
          content:
            application/json:
              schema:
                type: object
                required: [status]
                properties:
                  status: {type: string, const: ok}

  /readyz:
    get:
      security: []
      operationId: readyz
      summary: The database takes writes, the blob store answers, every worker is up and uploads are accepted
      responses:
        '200':
          description: Ready.
          content: {application/json: {schema: {$ref: '#/components/schemas/Readiness'}}}
        '503':
          description: Not ready; `checks` says why.
          content: {application/json: {schema: {$ref: '#/components/schemas/Readiness'}}}

  /metrics:
    get:
      operationId: metrics
      summary: Prometheus metrics (text exposition format 0.0.4)
      description: |
        `spinrate_http_requests_total{route,method,status}`,
        `spinrate_http_request_duration_seconds{route}`, `spinrate_queue_depth` and
        `spinrate_queue_oldest_age_seconds` (the shared queue, whichever process accepted the
        jobs), `spinrate_jobs_running_total_processes` (every worker process),
        `spinrate_queue_capacity`, `spinrate_jobs_running` (this process), `spinrate_workers_configured`,
        `spinrate_workers_alive`, `spinrate_job_duration_seconds`,
        `spinrate_jobs_finished_total{status}`, `spinrate_job_failures_total{code}`,
        `spinrate_uploads_rejected_total{code}`, `spinrate_http_connections_open`,
        `spinrate_http_connections_limit`, `spinrate_uploads_receiving`. Needs an admin key.
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The metrics.
          content:
            text/plain:
              schema: {type: string}

  /v1/capture-profile:
    post:
      operationId: createCaptureProfile
      summary: Recommend how a phone should film a spinning object
      description: |
        Stateless advice for the phone app. From the expected speed range, the object's size in
        the picture, its number of identical arms, the light, and the camera's capabilities as
        Camera2 reports them, it returns the frame rate, exposure, ISO, focus and white-balance
        locks to film with (as plain fields and as Camera2 `CaptureRequest` keys), the speeds
        those settings can measure, and warnings; or a 422 `capture_infeasible` with reasons.

        How the profile is chosen:
        - Frame rate: the highest one whose aliasing limit covers `expected_rpm.max`. An object
          with k identical arms looks the same every 360°/k, so at f fps it aliases from
          30·f/k RPM. A regular session (manual exposure possible) is preferred over a
          constrained high-speed one (≥ 120 fps, where Camera2 ignores manual exposure), and the
          object as it is over asking the user to mark one arm (`mark_one_arm`, which makes the
          limit 30·f RPM).
        - Exposure: the longest that keeps the rim blur 2π·r·(rpm/60)·t within `max_blur_px`
          (default 2 px) at `expected_rpm.max`, within `SENSOR_INFO_EXPOSURE_TIME_RANGE` and one
          frame time.
        - ISO: the one that keeps the brightness of the light reference (ISO × exposure time is
          constant), clamped to `SENSOR_INFO_SENSITIVITY_RANGE`; if even the lowest ISO is too
          bright the exposure is shortened instead.
        - Clip length: one full turn at the slowest expected speed (10 RPM when the range starts
          at 0), a 0.5 % precision of the fitted speed assuming 1° of per-frame angle noise, and
          at least 30 frames.

        App procedure: preview with automatic settings until focus and white balance settle on
        the spinning object, send the `before_recording` keys once, then record with the
        `capture_request` keys on the repeating request (a constrained high-speed session takes
        only the keys listed for it).
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/CaptureRequest'}
            examples:
              phone_30fps:
                summary: "30 fps phone (1/15000 s, ISO 50–3200): a 3-arm spinner up to 400 RPM"
                value:
                  expected_rpm: {min: 0, max: 400}
                  object: {radius_px: 200}
                  blade_count: 3
                  light: {level: bright_indoor}
                  video_size: {width: 1920, height: 1080}
                  camera:
                    control_ae_available_target_fps_ranges:
                    - [15, 30]
                    - [30, 30]
                    sensor_info_exposure_time_range: [66666, 500000000]
                    sensor_info_sensitivity_range: [50, 3200]
                    request_available_capabilities: [0, 1, 2, 5, 6]
                    lens_info_available_apertures: [1.8]
              phone_60fps:
                summary: "60 fps phone, metered light: a 3-arm spinner up to 500 RPM"
                value:
                  expected_rpm: {min: 0, max: 500}
                  object: {radius_px: 200}
                  blade_count: 3
                  light: {auto_exposure_time_ns: 4000000, auto_sensitivity: 200}
                  video_size: {width: 1920, height: 1080}
                  camera:
                    control_ae_available_target_fps_ranges:
                    - [15, 30]
                    - [30, 30]
                    - [30, 60]
                    - [60, 60]
                    sensor_info_exposure_time_range: [13000, 500000000]
                    sensor_info_sensitivity_range: [50, 6400]
                    request_available_capabilities: [BACKWARD_COMPATIBLE, MANUAL_SENSOR, RAW]
                    lens_info_available_apertures: [1.7]
              phone_120fps:
                summary: "120 fps high-speed phone: a marked fan 300–2500 RPM in daylight"
                value:
                  expected_rpm: {min: 300, max: 2500}
                  object: {diameter_fraction: 0.8}
                  blade_count: 1
                  light: {lux: 20000}
                  camera:
                    control_ae_available_target_fps_ranges:
                    - [15, 30]
                    - [30, 30]
                    - [60, 60]
                    high_speed_video_fps_ranges:
                    - [30, 120]
                    - [120, 120]
                    sensor_info_exposure_time_range: [13000, 500000000]
                    sensor_info_sensitivity_range: [50, 6400]
                    request_available_capabilities: [0, 1, 9]
                    lens_info_available_apertures: [1.8]
              phone_240fps:
                summary: "240 fps high-speed phone: the same fan"
                value:
                  expected_rpm: {min: 300, max: 2500}
                  object: {diameter_fraction: 0.8}
                  blade_count: 1
                  light: {lux: 20000}
                  camera:
                    control_ae_available_target_fps_ranges:
                    - [15, 30]
                    - [30, 30]
                    - [60, 60]
                    high_speed_video_fps_ranges:
                    - [30, 120]
                    - [120, 120]
                    - [30, 240]
                    - [240, 240]
                    sensor_info_exposure_time_range: [13000, 500000000]
                    sensor_info_sensitivity_range: [50, 6400]
                    request_available_capabilities: [0, 1, 9]
                    lens_info_available_apertures: [1.8]
      responses:
        '401': {$ref: '#/components/responses/Unauthorized'}
        '403': {$ref: '#/components/responses/Forbidden'}
        '200':
          description: The recommended profile.
          content:
            application/json:
              schema: {$ref: '#/components/schemas/CaptureProfile'}
              examples:
                phone_30fps:
                  summary: "30 fps phone (1/15000 s, ISO 50–3200): a 3-arm spinner up to 400 RPM"
                  value:
                    session: regular
                    fps: 30
                    fps_range: [30, 30]
                    frame_duration_ns: 33333333
                    manual_exposure: true
                    exposure_ns: 238732
                    shutter: 1/4189 s
                    iso: 3200
                    brightness_stops: -0.0845
                    focus_mode: auto_once_then_locked
                    ae_locked: true
                    af_locked: true
                    awb_locked: true
                    video_stabilization: false
                    mark_one_arm: true
                    capture_request:
                    - {key: CONTROL_MODE, value: 1, constant: CONTROL_MODE_AUTO}
                    - {key: CONTROL_AE_MODE, value: 0, constant: CONTROL_AE_MODE_OFF}
                    - {key: SENSOR_EXPOSURE_TIME, value: 238732}
                    - {key: SENSOR_SENSITIVITY, value: 3200}
                    - {key: SENSOR_FRAME_DURATION, value: 33333333}
                    - key: CONTROL_AE_TARGET_FPS_RANGE
                      value: [30, 30]
                    - {key: CONTROL_AF_MODE, value: 1, constant: CONTROL_AF_MODE_AUTO}
                    - {key: CONTROL_AWB_MODE, value: 1, constant: CONTROL_AWB_MODE_AUTO}
                    - {key: CONTROL_AWB_LOCK, value: true}
                    - {key: CONTROL_VIDEO_STABILIZATION_MODE, value: 0, constant: CONTROL_VIDEO_STABILIZATION_MODE_OFF}
                    before_recording:
                    - {key: CONTROL_AF_TRIGGER, value: 1, constant: CONTROL_AF_TRIGGER_START}
                    measurable: {min_rpm: 10.0, max_rpm: 400.0007, limited_by: motion_blur, aliasing_max_rpm: 900.0, symmetric_aliasing_max_rpm: 300.0,
                      blur_max_rpm: 400.0007}
                    at_max_rpm: {rpm: 400.0, rim_blur_px: 2.0, rim_blur_is_upper_bound: false, rotation_per_frame_deg: 80.0}
                    clip: {min_frames: 181, min_duration_s: 6.0333, limited_by: turns}
                    warnings:
                    - {code: aliasing_risk, message: 'A 3-arm object looks the same every 120°, so at 30 fps speeds from
                        300 RPM alias (400 RPM would look like 200 RPM turning backwards). Mark one arm (a sticker) so
                        the object is no longer symmetric: the limit is then 900 RPM.'}
                    - {code: light_flicker_risk, message: Lamps on mains power flicker at 100 or 120 Hz; at 1/4189 s frames
                        can differ in brightness or show moving bands. Prefer daylight or flicker-free (DC) lights.}
                    - {code: object_too_small, message: 'The object covers about 6 % of the frame; the method needs about
                        20 %. Film closer or zoom in, keeping the whole object in the picture.'}
                phone_60fps:
                  summary: "60 fps phone, metered light: a 3-arm spinner up to 500 RPM"
                  value:
                    session: regular
                    fps: 60
                    fps_range: [60, 60]
                    frame_duration_ns: 16666667
                    manual_exposure: true
                    exposure_ns: 190985
                    shutter: 1/5236 s
                    iso: 4189
                    brightness_stops: 0.0001
                    focus_mode: auto_once_then_locked
                    ae_locked: true
                    af_locked: true
                    awb_locked: true
                    video_stabilization: false
                    mark_one_arm: false
                    capture_request:
                    - {key: CONTROL_MODE, value: 1, constant: CONTROL_MODE_AUTO}
                    - {key: CONTROL_AE_MODE, value: 0, constant: CONTROL_AE_MODE_OFF}
                    - {key: SENSOR_EXPOSURE_TIME, value: 190985}
                    - {key: SENSOR_SENSITIVITY, value: 4189}
                    - {key: SENSOR_FRAME_DURATION, value: 16666667}
                    - key: CONTROL_AE_TARGET_FPS_RANGE
                      value: [60, 60]
                    - {key: CONTROL_AF_MODE, value: 1, constant: CONTROL_AF_MODE_AUTO}
                    - {key: CONTROL_AWB_MODE, value: 1, constant: CONTROL_AWB_MODE_AUTO}
                    - {key: CONTROL_AWB_LOCK, value: true}
                    - {key: CONTROL_VIDEO_STABILIZATION_MODE, value: 0, constant: CONTROL_VIDEO_STABILIZATION_MODE_OFF}
                    before_recording:
                    - {key: CONTROL_AF_TRIGGER, value: 1, constant: CONTROL_AF_TRIGGER_START}
                    measurable: {min_rpm: 10.0, max_rpm: 500.0024, limited_by: motion_blur, aliasing_max_rpm: 600.0, symmetric_aliasing_max_rpm: 600.0,
                      blur_max_rpm: 500.0024}
                    at_max_rpm: {rpm: 500.0, rim_blur_px: 2.0, rim_blur_is_upper_bound: false, rotation_per_frame_deg: 50.0}
                    clip: {min_frames: 361, min_duration_s: 6.0167, limited_by: turns}
                    warnings:
                    - {code: light_flicker_risk, message: Lamps on mains power flicker at 100 or 120 Hz; at 1/5236 s frames
                        can differ in brightness or show moving bands. Prefer daylight or flicker-free (DC) lights.}
                    - {code: object_too_small, message: 'The object covers about 6 % of the frame; the method needs about
                        20 %. Film closer or zoom in, keeping the whole object in the picture.'}
                phone_120fps:
                  summary: "120 fps high-speed phone: a marked fan 300–2500 RPM in daylight"
                  value:
                    session: constrained_high_speed
                    fps: 120
                    fps_range: [120, 120]
                    frame_duration_ns: null
                    manual_exposure: false
                    exposure_ns: null
                    shutter: null
                    iso: null
                    brightness_stops: null
                    focus_mode: auto_once_then_locked
                    ae_locked: true
                    af_locked: true
                    awb_locked: true
                    video_stabilization: false
                    mark_one_arm: false
                    capture_request:
                    - key: CONTROL_AE_TARGET_FPS_RANGE
                      value: [120, 120]
                    - {key: CONTROL_AE_LOCK, value: true}
                    - {key: CONTROL_AWB_LOCK, value: true}
                    before_recording:
                    - {key: CONTROL_AF_TRIGGER, value: 1, constant: CONTROL_AF_TRIGGER_START}
                    measurable: {min_rpm: 300.0, max_rpm: 54.5799, limited_by: motion_blur, aliasing_max_rpm: 3600.0,
                      symmetric_aliasing_max_rpm: null, blur_max_rpm: 54.5799}
                    at_max_rpm: {rpm: 2500.0, rim_blur_px: 91.6088, rim_blur_is_upper_bound: true, rotation_per_frame_deg: 125.0}
                    clip: {min_frames: 30, min_duration_s: 0.25, limited_by: frames}
                    warnings:
                    - {code: manual_exposure_unavailable, message: 'Only the constrained high-speed session (120 fps)
                        is fast enough, and it ignores manual exposure: exposure is left to auto-exposure and locked,
                        so the rim blur cannot be set. Light the object brightly so auto-exposure picks a short exposure.'}
                    - {code: motion_blur_risk, message: 'Auto-exposure may expose for up to 1/1235 s (one frame, or what
                        the lowest ISO needs in this light): the rim then smears by up to 91.6 px at 2500 RPM, and the
                        2.0 px limit holds only up to 55 RPM. More light lets auto-exposure pick a shorter exposure.'}
                phone_240fps:
                  summary: "240 fps high-speed phone: the same fan"
                  value:
                    session: constrained_high_speed
                    fps: 240
                    fps_range: [240, 240]
                    frame_duration_ns: null
                    manual_exposure: false
                    exposure_ns: null
                    shutter: null
                    iso: null
                    brightness_stops: null
                    focus_mode: auto_once_then_locked
                    ae_locked: true
                    af_locked: true
                    awb_locked: true
                    video_stabilization: false
                    mark_one_arm: false
                    capture_request:
                    - key: CONTROL_AE_TARGET_FPS_RANGE
                      value: [240, 240]
                    - {key: CONTROL_AE_LOCK, value: true}
                    - {key: CONTROL_AWB_LOCK, value: true}
                    before_recording:
                    - {key: CONTROL_AF_TRIGGER, value: 1, constant: CONTROL_AF_TRIGGER_START}
                    measurable: {min_rpm: 300.0, max_rpm: 54.5799, limited_by: motion_blur, aliasing_max_rpm: 7200.0,
                      symmetric_aliasing_max_rpm: null, blur_max_rpm: 54.5799}
                    at_max_rpm: {rpm: 2500.0, rim_blur_px: 91.6088, rim_blur_is_upper_bound: true, rotation_per_frame_deg: 62.5}
                    clip: {min_frames: 49, min_duration_s: 0.2042, limited_by: turns}
                    warnings:
                    - {code: manual_exposure_unavailable, message: 'Only the constrained high-speed session (240 fps)
                        is fast enough, and it ignores manual exposure: exposure is left to auto-exposure and locked,
                        so the rim blur cannot be set. Light the object brightly so auto-exposure picks a short exposure.'}
                    - {code: motion_blur_risk, message: 'Auto-exposure may expose for up to 1/1235 s (one frame, or what
                        the lowest ISO needs in this light): the rim then smears by up to 91.6 px at 2500 RPM, and the
                        2.0 px limit holds only up to 55 RPM. More light lets auto-exposure pick a shorter exposure.'}
        '400':
          description: The body is not JSON (`malformed_json`) or could not be read (`unreadable_body`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '413':
          description: The body is over the size limit (`body_too_large`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '415':
          description: The body is not sent as JSON (`unsupported_media_type`).
          content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
        '422':
          description: |
            A value is wrong (`invalid_field`, with `field`: a dotted path such as
            `camera.sensor_info_exposure_time_range` or `camera.control_ae_available_target_fps_ranges[1]`),
            or the camera cannot meet the request (`capture_infeasible`, with `reasons`:
            `frame_rate_too_low` when no frame rate avoids aliasing even with one arm marked,
            `motion_blur_unavoidable` when a required `max_blur_px` is out of reach).
          content:
            application/json:
              schema: {$ref: '#/components/schemas/CaptureErrorBody'}
              examples:
                infeasible:
                  summary: "3000 RPM, 3 arms, on the 30 fps phone"
                  value:
                    error:
                      code: capture_infeasible
                      message: '3000 RPM cannot be measured without aliasing: a 3-arm object needs at least 301 fps as
                        it is, or 101 fps with one arm marked, and this camera offers at most 30 fps, where the limit
                        is 900 RPM with one arm marked (300 RPM as it is).'
                      field: expected_rpm.max
                      reasons:
                      - {code: frame_rate_too_low, field: expected_rpm.max, message: '3000 RPM cannot be measured without
                          aliasing: a 3-arm object needs at least 301 fps as it is, or 101 fps with one arm marked, and
                          this camera offers at most 30 fps, where the limit is 900 RPM with one arm marked (300 RPM as
                          it is).'}
                invalid_field:
                  summary: "An empty frame-rate list"
                  value:
                    error: {code: invalid_field, message: must list at least one range, field: camera.control_ae_available_target_fps_ranges}

components:
  securitySchemes:
    apiKey:
      type: http
      scheme: bearer
      description: A token from `spinrate keys create` (shown once; only its SHA-256 is stored).

  responses:
    Unauthorized:
      description: No API key (`missing_api_key`) or an unknown or revoked one (`invalid_api_key`).
      headers:
        WWW-Authenticate:
          schema: {type: string, const: Bearer}
      content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}
    Forbidden:
      description: |
        The route needs an admin key (`admin_required`), or the request changes state and its
        `Origin` is another site (`cross_origin_refused`).
      content: {application/json: {schema: {$ref: '#/components/schemas/ErrorBody'}}}

  parameters:
    JobId:
      name: id
      in: path
      required: true
      schema: {type: string, format: uuid}

  schemas:
    ErrorBody:
      type: object
      required: [error]
      properties:
        error:
          type: object
          required: [code, message]
          properties:
            code:
              type: string
              description: Stable machine-readable code.
              example: invalid_metadata
            message:
              type: string
              description: For people; may change.
            field:
              type: string
              description: The metadata field or query parameter at fault.

    Metadata:
      type: object
      description: |
        Optional camera settings and measurement hints, as a JSON part. `null` means absent;
        unknown fields and repeated keys are refused (422 `invalid_metadata` naming the field).
      additionalProperties: false
      properties:
        fps:
          type: number
          exclusiveMinimum: 0
          maximum: 10000
          description: Frame rate the camera was set to; used only when the clip's timestamps are broken.
        iso: {type: number, minimum: 1, maximum: 10000000}
        exposure_ns: {type: integer, minimum: 1, maximum: 60000000000}
        focus_distance: {type: number, minimum: 0, maximum: 1000000}
        device: {type: string, minLength: 1, maxLength: 200}
        view_angle_deg:
          type: number
          minimum: 0
          exclusiveMaximum: 90
          description: Angle between the camera's axis and the rotation axis (0 = head-on).
        expected_rpm:
          description: |
            `{"min", "max"}` with 0 ≤ min < max ≤ 1000000, as in the capture profile (the pair
            `[min, max]` is accepted too). Stored and shown as `{"min", "max"}`.
          oneOf:
            - type: object
              required: [min, max]
              additionalProperties: false
              properties:
                min: {type: number}
                max: {type: number}
            - type: array
              items: {type: number}
              minItems: 2
              maxItems: 2
        blade_count:
          type: integer
          minimum: 1
          maximum: 360
          description: Identical blades or arms (`arm_count` is accepted as its other name).
        roi:
          description: Region of interest in display pixels, at least 16×16, inside the picture.
          oneOf:
            - type: object
              required: [x, y, width, height]
              additionalProperties: false
              properties:
                x: {type: integer, minimum: 0}
                y: {type: integer, minimum: 0}
                width: {type: integer, minimum: 16}
                height: {type: integer, minimum: 16}
            - type: array
              items: {type: integer, minimum: 0}
              minItems: 4
              maxItems: 4
        window:
          type: array
          description: >-
            [start_s, end_s] seconds from the first frame; end may be null (to the end). The
            measurement window; without one it is the clip's first 1.5 s. It holds at most 64
            frames (a slow-motion clip fills them sooner); where those span less than 0.6 s and
            less than a turn, an `ok` answer is the angle series' speed over the whole window
            (see diagnostics.window and the notes). The speed profile still covers the whole
            clip (or, with a window, the window and 4 s of context).
          items: {type: [number, 'null']}
          minItems: 2
          maxItems: 2
        method:
          type: string
          enum: [fused, tracks, polar]

    JobStatus:
      type: string
      enum: [queued, running, succeeded, failed, canceled]

    Job:
      type: object
      required: [id, status, progress, created_at, started_at, finished_at, attempts,
                 cancel_requested, metadata, input, warnings, result, error, links]
      properties:
        id: {type: string, format: uuid}
        status: {$ref: '#/components/schemas/JobStatus'}
        progress: {type: number, minimum: 0, maximum: 1}
        created_at: {type: string, format: date-time}
        started_at: {type: [string, 'null'], format: date-time}
        finished_at: {type: [string, 'null'], format: date-time}
        attempts:
          type: integer
          description: Times a worker started the job (more than 1 after a restart mid-job).
        cancel_requested: {type: boolean}
        metadata: {$ref: '#/components/schemas/Metadata'}
        input:
          type: object
          required: [filename, size_bytes, clip]
          properties:
            filename: {type: [string, 'null']}
            size_bytes: {type: integer}
            clip: {$ref: '#/components/schemas/ClipInfo'}
        warnings:
          type: array
          description: |
            Why a good measurement is unlikely, judged when the upload is accepted from the
            metadata (`fps`, `exposure_ns`, `expected_rpm`, `blade_count`, the `roi`'s shorter
            side as the object's diameter) and the probed clip (measured frame rate, picture
            size, duration, frames). Only known facts are judged: a missing fact never warns.
            The job is still measured. Codes seen here: `aliasing_risk`, `motion_blur_risk`,
            `clip_too_short`, `object_too_small`, `low_frame_rate`, `frame_rate_mismatch`.
            Empty for jobs accepted before the service made these checks.
          items: {$ref: '#/components/schemas/CaptureWarning'}
          example:
            - code: aliasing_risk
              message: >-
                At 30.0 fps a 3-arm object aliases from 300 RPM, inside the expected range up to
                500 RPM: mark one arm when filming (the limit is then 900 RPM).
        result:
          oneOf:
            - {$ref: '#/components/schemas/Result'}
            - {type: 'null'}
        error:
          oneOf:
            - type: object
              required: [code, message]
              properties:
                code:
                  type: string
                  description: |
                    Engine codes (`too_few_frames`, `corrupt_video`, `tracker_failed`, …),
                    `job_timeout`, `engine_crashed`, `internal_error`.
                message: {type: string}
            - {type: 'null'}
        links:
          type: object
          properties:
            self: {type: string}
            cancel: {type: string}
            diagnostics: {type: string}
            overlay: {type: string, description: The overlay picture (once the job has succeeded).}
            plot: {type: string, description: The plot (once the job has succeeded).}

    JobList:
      type: object
      required: [jobs, next_cursor]
      properties:
        jobs:
          type: array
          items: {$ref: '#/components/schemas/Job'}
        next_cursor:
          type: [string, 'null']
          description: Pass as `cursor` for the next page; null on the last page.

    ClipInfo:
      type: object
      properties:
        container: {type: string}
        codec: {type: string}
        width: {type: integer, description: Display width after rotation metadata.}
        height: {type: integer}
        rotation_deg: {type: integer}
        duration_s: {type: number}
        frame_count: {type: integer}
        measured_fps: {type: number}
        nominal_fps: {type: [number, 'null']}
        dropped_frames: {type: integer}
        duplicated_frames: {type: integer}

    Candidate:
      type: object
      properties:
        rpm: {type: number}
        score: {type: number, minimum: 0, maximum: 1}
        origin:
          type: string
          enum: [measured, symmetry, alias, repeat]
          description: >-
            measured — a polar hypothesis; symmetry — a symmetric copy of it; alias — a speed
            giving the same frames; repeat — the picture's repeat period taken as one whole turn.

    MethodEstimate:
      type: object
      properties:
        method:
          type: string
          description: tracks (the thesis's pipeline), homography, polar, self_similarity.
        rpm: {type: [number, 'null']}
        rpm_uncertainty: {type: [number, 'null']}
        note: {type: [string, 'null']}

    Result:
      type: object
      description: The engine's measurement (its diagnostics are served separately).
      required: [rpm, rpm_uncertainty, status, candidates, flags, profile]
      properties:
        rpm: {type: [number, 'null']}
        rpm_uncertainty: {type: [number, 'null']}
        status:
          type: string
          enum: [ok, ambiguous, failed]
          description: ok — one speed explains the clip; ambiguous — see candidates; failed — see flags.
        candidates:
          type: array
          description: >-
            Every speed that gives the same frames (the whole alias ladder of a symmetric or
            fast object, up to 1.5 turns per frame or 3000 RPM, whichever is more, or the
            expected range's top), the answer's first, then by physical plausibility: what
            the motion blur allows, then the slowest.
          items: {$ref: '#/components/schemas/Candidate'}
        decided_by:
          type: [string, 'null']
          enum: [frames, expected_rpm, blade_count, motion_blur, null]
          description: >-
            What settled an ok answer among the speeds that give the same frames: the frames
            alone (a step well inside the sampling limit, and not ruled out by the rolling
            shutter's shear), the expected_rpm hint (one candidate in range), the blade_count
            hint, or the motion blur within a frame measured against the metadata's
            exposure_ns. Absent unless status is ok.
        methods:
          type: array
          items: {$ref: '#/components/schemas/MethodEstimate'}
        profile:
          type: array
          description: >-
            Speed over time, from local fits of the angle series: over the whole clip (with a
            window, over its excerpt), not only the measurement window.
          items:
            type: object
            properties:
              t_s: {type: number}
              rpm: {type: number}
              rpm_uncertainty: {type: number}
        rpm_change_per_s: {type: [number, 'null']}
        flags:
          type: array
          items:
            type: string
            enum: [too_few_reliable_points, low_texture, camera_motion, dropped_frames,
                   duplicated_frames, view_too_oblique, symmetric_object, aliased,
                   methods_disagree, no_rotation, too_few_frames, speed_changing,
                   hint_excludes_all]
        timings_ms:
          type: object
          description: >-
            Wall time per stage in milliseconds, and `total`, the whole measurement's. The
            stages after `decode` partly run while decoding goes on, so they can add up to
            more than the total.
          additionalProperties: {type: number}
        clip: {$ref: '#/components/schemas/ClipInfo'}

    DiagnosticsDocument:
      type: object
      required: [job_id, diagnostics, methods, timings_ms, clip]
      properties:
        job_id: {type: string, format: uuid}
        diagnostics:
          type: object
          description: The engine's stage figures.
          properties:
            tracker: {type: string}
            analysed_frames: {type: integer, description: Frames in the measurement window.}
            window:
              type: [object, 'null']
              description: >-
                The span the answer's speed was measured over: the window asked for or chosen,
                its first frames where it held more than are measured at once, or the angle
                series' span over it where the answer was carried over the whole window.
              properties:
                start_s: {type: number}
                end_s: {type: number}
            working_scale: {type: number}
            object_ellipse:
              oneOf:
                - {$ref: '#/components/schemas/Ellipse'}
                - {type: 'null'}
            tracks:
              type: array
              items:
                type: object
                properties:
                  x: {type: number}
                  y: {type: number}
                  ellipse:
                    oneOf:
                      - {$ref: '#/components/schemas/Ellipse'}
                      - {type: 'null'}
                  kept: {type: boolean}
            tracks_total: {type: integer}
            tracks_kept: {type: integer}
            polar_ring:
              type: [array, 'null']
              items: {type: number}
            angle_series:
              type: array
              description: >-
                [t_s, degrees] per frame difference, over the whole clip; past the excerpt
                only the frames used (a slow object in a slow-motion clip skips some).
              items:
                type: array
                items: {type: number}
            angle_fit:
              type: [array, 'null']
              description: '[intercept °, slope °/s].'
              items: {type: number}
            symmetry_order: {type: integer}
            self_similarity_period_s: {type: [number, 'null']}
            view_angle_deg: {type: [number, 'null']}
            rolling_shutter_turn_deg:
              type: [number, 'null']
              description: >-
                Degrees the object turned while a rolling shutter read one frame out, undone
                before the polar match; absent or null when none was found.
            edge_smear_deg:
              type: [number, 'null']
              description: >-
                The least arc, degrees, the object's edges are smeared over within a frame (a
                lower bound on its turn per frame interval, read without the exposure time);
                null when the frames cannot tell.
            veil_depth:
              type: [number, 'null']
              description: >-
                How far a bladed rotor's cover spans against its mean cover: 1 or more for
                blades that leave the scene behind uncovered between them, less for a fan
                blurred into a veil past its fold (whose slow apparent turn is then not
                settled); null for an object with no symmetry or when the frames cannot tell.
            notes:
              type: array
              items: {type: string}
        methods:
          type: array
          items: {$ref: '#/components/schemas/MethodEstimate'}
        timings_ms:
          type: object
          description: >-
            Wall time per stage in milliseconds, and `total`, the whole measurement's. The
            stages after `decode` partly run while decoding goes on, so they can add up to
            more than the total.
          additionalProperties: {type: number}
        clip: {$ref: '#/components/schemas/ClipInfo'}

    Ellipse:
      type: object
      description: In display pixels of the original clip; theta in radians from +x towards +y.
      properties:
        cx: {type: number}
        cy: {type: number}
        a: {type: number}
        b: {type: number}
        theta: {type: number}

    Readiness:
      type: object
      required: [status, checks]
      properties:
        status: {type: string, enum: [ready, not_ready]}
        checks:
          type: object
          properties:
            database:
              type: string
              description: '`ok`, or why it cannot take writes now (`database_busy`, `storage_full`, `internal_error`).'
            blob_store:
              type: string
              enum: [ok, blob_store_unavailable]
              description: 'Whether the store of clips and pictures (the data directory, or the S3 bucket of a scaled-out service) answers.'
            storage:
              type: string
              enum: [ok, storage_full]
              description: '`storage_full` while less than 64 MiB is free in the data directory.'
            workers:
              type: object
              properties:
                configured: {type: integer}
                alive: {type: integer}
            accepting_jobs: {type: boolean}

    CaptureRequest:
      type: object
      description: |
        What the app knows. Camera fields carry the values of the `CameraCharacteristics` keys
        they are named after. Unknown fields are refused (422 naming the field).
      additionalProperties: false
      required: [expected_rpm, object, camera]
      properties:
        expected_rpm:
          type: object
          description: The speed range to plan for, 0 ≤ min < max ≤ 1000000 RPM.
          additionalProperties: false
          required: [min, max]
          properties:
            min: {type: number, minimum: 0}
            max: {type: number, exclusiveMinimum: 0, maximum: 1000000}
        object:
          type: object
          description: |
            The object's size in the picture: exactly one of `radius_px` (measured at
            `at_width`×`at_height`, default the recording size; scaled by the shorter sides) or
            `diameter_fraction` (of the frame's shorter side). The whole object must be in the
            picture.
          additionalProperties: false
          properties:
            radius_px: {type: number, exclusiveMinimum: 0}
            at_width: {type: integer, minimum: 16, maximum: 16384}
            at_height: {type: integer, minimum: 16, maximum: 16384}
            diameter_fraction: {type: number, exclusiveMinimum: 0, maximum: 1}
        blade_count:
          type: integer
          minimum: 1
          maximum: 360
          description: |
            Identical arms or blades (k-fold symmetry), if known (`arm_count` is accepted as its
            older name). Without it the limits assume an object without symmetry (warning
            `arm_count_unknown`).
        light:
          type: object
          description: |
            Exactly one of `lux`, `level`, or the exposure the camera's auto-exposure chose for
            the scene (`auto_exposure_time_ns` with `auto_sensitivity`: the `CaptureResult` values
            of `SENSOR_EXPOSURE_TIME` and `SENSOR_SENSITIVITY` in auto mode, the best reference).
            Lux figures assume the incident-light equation with C = 250 and are good to about a
            stop. Absent: 300 lux is assumed (warning `light_level_unknown`).
          additionalProperties: false
          properties:
            lux: {type: number, exclusiveMinimum: 0, maximum: 200000}
            level:
              type: string
              enum: [dim, indoor, bright_indoor, overcast, daylight, direct_sun]
              description: Taken as 50, 300, 1000, 5000, 20000 and 100000 lux.
            auto_exposure_time_ns: {type: integer, minimum: 1, maximum: 10000000000}
            auto_sensitivity: {type: integer, minimum: 1}
        video_size:
          type: object
          description: The size the video is recorded at; default 1920×1080.
          additionalProperties: false
          required: [width, height]
          properties:
            width: {type: integer, minimum: 16, maximum: 16384}
            height: {type: integer, minimum: 16, maximum: 16384}
        max_blur_px:
          type: number
          exclusiveMinimum: 0
          maximum: 1000
          description: |
            The largest acceptable rim blur. When given it is a requirement (422
            `capture_infeasible` if out of reach); otherwise 2 px is the target and a miss is the
            warning `motion_blur_risk`.
        camera:
          type: object
          additionalProperties: false
          required: [control_ae_available_target_fps_ranges, request_available_capabilities]
          properties:
            control_ae_available_target_fps_ranges:
              type: array
              minItems: 1
              description: '`CONTROL_AE_AVAILABLE_TARGET_FPS_RANGES` as `[lower, upper]` pairs (regular session).'
              items: {$ref: '#/components/schemas/FpsRange'}
            high_speed_video_fps_ranges:
              type: array
              description: |
                `StreamConfigurationMap.getHighSpeedVideoFpsRanges()`, for a constrained
                high-speed session (used only when the regular ranges are too slow; exposure stays
                automatic there).
              items: {$ref: '#/components/schemas/FpsRange'}
            sensor_info_exposure_time_range:
              type: array
              description: '`SENSOR_INFO_EXPOSURE_TIME_RANGE` in ns; required with MANUAL_SENSOR.'
              items: {type: integer, minimum: 1}
              minItems: 2
              maxItems: 2
            sensor_info_sensitivity_range:
              type: array
              description: '`SENSOR_INFO_SENSITIVITY_RANGE` (ISO); required with MANUAL_SENSOR.'
              items: {type: integer, minimum: 1}
              minItems: 2
              maxItems: 2
            request_available_capabilities:
              type: array
              description: |
                `REQUEST_AVAILABLE_CAPABILITIES`: the integers Android reports, or their names with
                or without the `REQUEST_AVAILABLE_CAPABILITIES_` prefix. Manual exposure needs
                `MANUAL_SENSOR` (1).
              items:
                oneOf:
                  - {type: integer, minimum: 0}
                  - {type: string}
            lens_info_available_apertures:
              type: array
              description: '`LENS_INFO_AVAILABLE_APERTURES` (f-numbers); the widest is used. Default f/1.8.'
              minItems: 1
              items: {type: number, minimum: 0.5}

    FpsRange:
      type: array
      description: '[lower, upper] frames per second, 1 ≤ lower ≤ upper ≤ 1000.'
      items: {type: integer, minimum: 1, maximum: 1000}
      minItems: 2
      maxItems: 2

    Camera2Setting:
      type: object
      required: [key, value]
      properties:
        key:
          type: string
          description: The `CaptureRequest` key name, e.g. `SENSOR_EXPOSURE_TIME`.
        value:
          description: |
            What the key's setter takes: an integer (`Integer`, `Long`), a boolean, or
            `[lower, upper]` for a `Range<Integer>`.
          oneOf:
            - {type: integer}
            - {type: boolean}
            - {$ref: '#/components/schemas/FpsRange'}
        constant:
          type: string
          description: The `CameraMetadata` constant the value stands for, for enumerated keys.

    CaptureWarning:
      type: object
      description: A warning about how a clip is (or would be) filmed; also on jobs (`Job.warnings`).
      required: [code, message]
      properties:
        code:
          type: string
          enum: [aliasing_risk, motion_blur_risk, clip_too_short, object_too_small, low_frame_rate,
                 frame_rate_mismatch, manual_exposure_unavailable, underexposed, overexposed,
                 light_level_unknown, arm_count_unknown, light_flicker_risk, clip_exceeds_limits]
        message: {type: string, description: For people; may change.}

    CaptureProfile:
      type: object
      required: [session, fps, fps_range, frame_duration_ns, manual_exposure, exposure_ns, shutter,
                 iso, brightness_stops, focus_mode, ae_locked, af_locked, awb_locked,
                 video_stabilization, mark_one_arm, capture_request, before_recording, measurable,
                 at_max_rpm, clip, warnings]
      properties:
        session:
          type: string
          enum: [regular, constrained_high_speed]
          description: The Camera2 session type (`SESSION_REGULAR` or `SESSION_HIGH_SPEED`).
        fps:
          type: integer
          description: |
            The frame rate every limit is computed for: the fixed rate, or with automatic exposure
            over a variable range, the range's lower bound (the rate it may fall to).
        fps_range: {$ref: '#/components/schemas/FpsRange'}
        frame_duration_ns:
          type: [integer, 'null']
          description: '`SENSOR_FRAME_DURATION` with manual exposure.'
        manual_exposure: {type: boolean}
        exposure_ns: {type: [integer, 'null'], description: Null when exposure is automatic.}
        shutter: {type: [string, 'null'], example: 1/4189 s}
        iso: {type: [integer, 'null']}
        brightness_stops:
          type: [number, 'null']
          description: log2(achieved / correct brightness); 0 on target, −1 half as bright.
        focus_mode:
          type: string
          enum: [auto_once_then_locked]
          description: Focus once on the object (`CONTROL_AF_TRIGGER_START`), then hold the lens.
        ae_locked: {type: boolean, description: Exposure fixed (manual or `CONTROL_AE_LOCK`).}
        af_locked: {type: boolean}
        awb_locked: {type: boolean}
        video_stabilization:
          type: boolean
          description: Always false; stabilisation warps each frame differently.
        mark_one_arm:
          type: boolean
          description: Put a sticker on one arm so the object is no longer symmetric; the limits assume it.
        capture_request:
          type: array
          description: Keys for the repeating recording request.
          items: {$ref: '#/components/schemas/Camera2Setting'}
        before_recording:
          type: array
          description: Keys for one request sent before recording starts.
          items: {$ref: '#/components/schemas/Camera2Setting'}
        measurable:
          type: object
          required: [min_rpm, max_rpm, limited_by, aliasing_max_rpm, symmetric_aliasing_max_rpm,
                     blur_max_rpm]
          properties:
            min_rpm:
              type: number
              description: The slowest speed the recommended clip length is sized for.
            max_rpm:
              type: number
              description: The fastest measurable speed, the lower of the two limits.
            limited_by: {type: string, enum: [aliasing, motion_blur]}
            aliasing_max_rpm:
              type: number
              description: 30·fps/k, for the object as it will be filmed (k = 1 when `mark_one_arm`).
            symmetric_aliasing_max_rpm:
              type: [number, 'null']
              description: The aliasing limit if the arms stay identical (objects with arm_count > 1).
            blur_max_rpm:
              type: number
              description: |
                Where the rim blur reaches the limit. With automatic exposure it is computed for
                the longest exposure auto-exposure may pick, so the true limit is at least this.
        at_max_rpm:
          type: object
          required: [rpm, rim_blur_px, rim_blur_is_upper_bound, rotation_per_frame_deg]
          properties:
            rpm: {type: number}
            rim_blur_px: {type: number}
            rim_blur_is_upper_bound: {type: boolean}
            rotation_per_frame_deg: {type: number}
        clip:
          type: object
          required: [min_frames, min_duration_s, limited_by]
          properties:
            min_frames: {type: integer}
            min_duration_s: {type: number}
            limited_by: {type: string, enum: [turns, precision, frames]}
        warnings:
          type: array
          items: {$ref: '#/components/schemas/CaptureWarning'}

    CaptureErrorBody:
      type: object
      description: An `ErrorBody`; `capture_infeasible` also lists every reason.
      required: [error]
      properties:
        error:
          type: object
          required: [code, message]
          properties:
            code: {type: string, enum: [invalid_field, capture_infeasible]}
            message: {type: string}
            field: {type: string, description: The request field at fault (dotted path).}
            reasons:
              type: array
              items:
                type: object
                required: [code, field, message]
                properties:
                  code: {type: string, enum: [frame_rate_too_low, motion_blur_unavoidable]}
                  field: {type: string}
                  message: {type: string}
