/* JPEG to 8-bit grey with libjpeg(-turbo), decoding only the rows and columns asked for:
 * jpeg_crop_scanline narrows every output row to a column range (widened to whole iMCU
 * columns), jpeg_skip_scanlines passes over row groups nobody asked for without their IDCT.
 * The entropy decoding of the whole image stays (Huffman is sequential). The pixels decoded are
 * exactly those of a full decode of the same file with the same library. Errors longjmp back
 * here and come out as a message; nothing is printed. Owns nothing beyond one decode. */
#include <setjmp.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <jpeglib.h>

struct wv_error {
  struct jpeg_error_mgr pub;
  jmp_buf jump;
};

static void wv_error_exit(j_common_ptr cinfo) {
  struct wv_error *err = (struct wv_error *)cinfo->err;
  longjmp(err->jump, 1);
}

static void wv_silent(j_common_ptr cinfo) { (void)cinfo; }

/* Returns 0 when decoded; 1 when this JPEG is not one this path decodes (a colour space other
 * than grey or YCbCr, or a size other than width x height): decode it another way; 2 when the
 * file is damaged (msg says how).
 * rows: height flags, in: 1 for a row wanted; out: 1 for every row decoded (whole row groups are
 * decoded when any of their rows is wanted). NULL: every row.
 * x0, x1: the columns wanted, [x0, x1); x1 == 0: all. *cx0, *cx1: the columns decoded. */
int wv_jpeg_grey(const unsigned char *data, unsigned long len, unsigned char *out,
                 size_t stride, unsigned width, unsigned height, unsigned char *rows,
                 unsigned x0, unsigned x1, unsigned *cx0, unsigned *cx1, char *msg,
                 size_t msglen) {
  struct jpeg_decompress_struct cinfo;
  struct wv_error err;
  volatile int status = 0;

  cinfo.err = jpeg_std_error(&err.pub);
  err.pub.error_exit = wv_error_exit;
  err.pub.output_message = wv_silent;
  if (setjmp(err.jump)) {
    if (msg && msglen) {
      char text[JMSG_LENGTH_MAX];
      (*cinfo.err->format_message)((j_common_ptr)&cinfo, text);
      snprintf(msg, msglen, "%s", text);
    }
    jpeg_destroy_decompress(&cinfo);
    return 2;
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, data, len);
  jpeg_read_header(&cinfo, TRUE);
  if ((cinfo.jpeg_color_space != JCS_GRAYSCALE && cinfo.jpeg_color_space != JCS_YCbCr) ||
      cinfo.image_width != width || cinfo.image_height != height) {
    jpeg_destroy_decompress(&cinfo);
    return 1;
  }
  cinfo.out_color_space = JCS_GRAYSCALE;
  jpeg_start_decompress(&cinfo);
  if (cinfo.output_components != 1 || cinfo.output_width != width ||
      cinfo.output_height != height) {
    jpeg_abort_decompress(&cinfo);
    jpeg_destroy_decompress(&cinfo);
    return 1;
  }
  JDIMENSION left = 0, cols = width;
  if (x1 > x0 && x1 <= width && (x0 > 0 || x1 < width)) {
    left = x0;
    cols = x1 - x0;
    jpeg_crop_scanline(&cinfo, &left, &cols);
  }
  *cx0 = left;
  *cx1 = left + cols;
  /* Rows come in groups of the iMCU height: a group is decoded whole or skipped whole (skipping
   * part of one still costs its IDCT). */
  unsigned group = (unsigned)cinfo.max_v_samp_factor * (unsigned)DCTSIZE;
  if (group == 0)
    group = DCTSIZE;
  while (cinfo.output_scanline < height) {
    unsigned y = cinfo.output_scanline;
    unsigned end = y + group < height ? y + group : height;
    int want = rows == NULL;
    for (unsigned k = y; !want && k < end; k++)
      want = rows[k] != 0;
    if (!want) {
      /* Skipping into the end of the image also ends the entropy decoding there. */
      jpeg_skip_scanlines(&cinfo, end - y);
      continue;
    }
    for (unsigned k = y; k < end; k++) {
      JSAMPROW row = out + (size_t)k * stride + left;
      if (jpeg_read_scanlines(&cinfo, &row, 1) != 1) {
        if (msg && msglen)
          snprintf(msg, msglen, "the decoder stopped at row %u of %u", k, height);
        status = 2;
        break;
      }
      if (rows)
        rows[k] = 1;
    }
    if (status)
      break;
  }
  if (rows)
    for (unsigned k = 0; k < height; k++)
      rows[k] = rows[k] ? 1 : 0;
  if (status) {
    jpeg_abort_decompress(&cinfo);
  } else {
    jpeg_finish_decompress(&cinfo);
  }
  jpeg_destroy_decompress(&cinfo);
  return status;
}
